//! Host throughput of the whole stereo core (rows in, mixtures out) on
//! synthetic frames from the testkit: the default 320×240 rig and a
//! 1390-pixel-wide rig (the width of the real evaluation pairs).
//! `cargo bench -p glance-firmware --features testkit --bench core`;
//! criterion reports throughput in bytes = pixels of both images.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glance_firmware::testkit::{Bar, Camera, Scene, SplitMix64};
use glance_firmware::{Config, FnSink, Mixture, StereoCore};

fn frames<const W: usize>(cfg: &Config, h: usize, scale: f32) -> (Vec<[u8; W]>, Vec<[u8; W]>) {
    let mut scene = Scene::<8> {
        bars: heapless::Vec::new(),
        background: 90.0,
        noise: 2.0,
        mount_height: 0.5,
    };
    for (x, z, i) in [
        (-0.9f32, 5.0f32, 170.0f32),
        (-0.4, 4.0, 30.0),
        (0.0, 3.0, 200.0),
        (0.5, 2.5, 140.0),
        (0.9, 3.5, 40.0),
    ] {
        let _ = scene.bars.push(Bar {
            x,
            z,
            half_width: 0.08 / scale.max(1.0),
            height: 1.5,
            intensity: i,
        });
    }
    let mut rng = SplitMix64::new(1);
    let (mut l, mut r) = (vec![[0u8; W]; h], vec![[0u8; W]; h]);
    for v in 0..h {
        scene.render_row(&cfg.rig, Camera::Left, v as i32, &mut l[v], &mut rng);
        scene.render_row(&cfg.rig, Camera::Right, v as i32, &mut r[v], &mut rng);
    }
    (l, r)
}

fn run<const W: usize, const C: usize, const S: usize>(
    core: &mut StereoCore<W, C, S>,
    l: &[[u8; W]],
    r: &[[u8; W]],
) -> u16 {
    core.begin(0);
    for (a, b) in l.iter().zip(r) {
        let _ = core.push_rows(a, b);
    }
    core.finish(&mut FnSink(|_: &Mixture| Ok::<(), ()>(())))
        .mixtures
}

fn bench(c: &mut Criterion) {
    let cfg = Config::DEFAULT;
    let (l, r) = frames::<320>(&cfg, 240, 1.0);
    let mut qvga = Box::new(glance_firmware::Qvga::new(cfg));
    let mut g = c.benchmark_group("stereo_core");
    g.throughput(Throughput::Bytes(2 * 320 * 240));
    g.bench_function("qvga_320x240", |b| b.iter(|| run(&mut qvga, &l, &r)));

    // Full-width rig: same geometry scaled to 1390×1110 (f and principal point ×4.34).
    let s = 1390.0 / 320.0;
    let mut wide_cfg = cfg;
    wide_cfg.rig.f *= s;
    wide_cfg.rig.cx = 694.5;
    wide_cfg.rig.cy = 554.5;
    wide_cfg.thresholds.d_max *= s;
    let (l, r) = frames::<1390>(&wide_cfg, 1110, 1.0);
    let mut wide = Box::new(glance_firmware::Wide::<1390>::new(wide_cfg));
    g.throughput(Throughput::Bytes(2 * 1390 * 1110));
    g.bench_function("wide_1390x1110", |b| b.iter(|| run(&mut wide, &l, &r)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
