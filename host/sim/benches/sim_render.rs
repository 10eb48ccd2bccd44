//! Speed of the simulated stereo camera: one 320×240 stereo pair of the demo
//! world (model.md §1 default rig), 16× horizontal supersampling, with noise.
//! Target: a few milliseconds per pair.
//!
//! `cargo bench -p glance-sim --bench sim_render`

use criterion::{criterion_group, criterion_main, Criterion};
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_sim::{StereoCamera, StereoFrame};

fn render(c: &mut Criterion) {
    let scene = glance_sim::demo::DemoScene::builtin().expect("the built-in demo scene parses");
    let cam = StereoCamera::new(Rig::default(), 2.0);
    let pose = Pose::new(
        scene.robot.start[0],
        scene.robot.start[1],
        scene.robot.heading_deg.to_radians(),
    );
    let mut frame = StereoFrame::new(320, 240);
    let mut seed = 0u64;
    c.bench_function("render 320x240 stereo pair, demo world", |b| {
        b.iter(|| {
            seed += 1;
            cam.render_into(&scene.world, &pose, seed, &mut frame);
            frame.left[160]
        })
    });
}

criterion_group!(benches, render);
criterion_main!(benches);
