//! Fuzz the scene-file parsers: the planner's (`glance plan`, then the
//! validation that builds the planning problem) and the demo's
//! (`glance demo`, `glance daemon --scene`): no panic, every error names
//! a field (`glance_host_fuzz::check_parser`). Seed the corpus with
//! `host/scenes/*.toml`.
#![no_main]

use glance_host_fuzz::check_parser;
use glance_planner::scene::Scene;
use glance_sim::demo::DemoScene;
use libfuzzer_sys::fuzz_target;

/// Top-level fields of the planner's scene files.
const SCENE: &[&str] = &[
    "name",
    "description",
    "max_observations",
    "goal",
    "robot",
    "segment",
    "rig",
    "obstacles",
    "gaps",
    "detour",
    "viewpoints",
];
/// Top-level fields of the demo's scene files (`world.*` for the world).
const DEMO: &[&str] = &[
    "name",
    "description",
    "goal",
    "max_observations",
    "robot",
    "detour",
    "gaps",
    "viewpoints",
    "world",
];

fuzz_target!(|data: &[u8]| {
    check_parser(data, SCENE, |t| {
        let s = Scene::from_toml_str(t).map_err(|e| e.to_string())?;
        s.problem().map(|_| ()).map_err(|e| e.to_string())
    });
    check_parser(data, DEMO, |t| DemoScene::parse(t).map(|_| ()));
});
