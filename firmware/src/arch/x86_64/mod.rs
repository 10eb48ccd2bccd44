//! The x86-64 paths: the interior of the host edge scan in SSE2 lanes
//! ([`edge`]).

pub(crate) mod edge;
