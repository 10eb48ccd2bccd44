//! Print the scene of one world of the default suite (debugging aid).
fn main() {
    let seed: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let s = glance_sim::suite::Suite::builtin().unwrap();
    let g = glance_sim::suite::generate(&s, seed).unwrap();
    println!("{}", toml::to_string(&g.scene).unwrap());
}
