//! Print one world of a suite as a demo scene file, to look at it with
//! `glance demo --scene FILE`:
//! `cargo run --release -p glance-sim --example dump_world SEED [SUITE]`
//! (SEED as in the `seed` column of `glance bench closed-loop --out`).
fn main() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args
        .next()
        .and_then(|s| s.parse().ok())
        .ok_or("usage: dump_world SEED [SUITE]")?;
    let suite = match args.next() {
        Some(p) => glance_sim::suite::Suite::load(std::path::Path::new(&p))?,
        None => glance_sim::suite::Suite::builtin()?,
    };
    let g = glance_sim::suite::generate(&suite, seed).map_err(|e| e.to_string())?;
    println!("{}", toml::to_string(&g.scene).map_err(|e| e.to_string())?);
    Ok(())
}
