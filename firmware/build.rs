// The cfg alias `glance_m4` (Cortex-M4F), defined once for the protocol
// and the firmware crates.
include!("../protocol/build.rs");
