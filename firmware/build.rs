// Build script: defines the cfg alias `glance_m4` for the Cortex-M4F
// target (32-bit ARM with the hard-float ABI, `thumbv7em-none-eabihf`),
// the one condition under which the crate's assembly and Cortex-M4-only
// code are compiled.

fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rustc-check-cfg=cfg(glance_m4)");
    let var = |name: &str| std::env::var(name).unwrap_or_default();
    if var("CARGO_CFG_TARGET_ARCH") == "arm" && var("CARGO_CFG_TARGET_ABI") == "eabihf" {
        println!("cargo::rustc-cfg=glance_m4");
    }
}
