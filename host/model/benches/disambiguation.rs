//! Cost of the disambiguation check and of one fusion step, which the
//! planner and the daemon call per candidate viewpoint and per capture.
//! `cargo bench -p glance-model --bench disambiguation`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use glance_model::disambiguation::{aim_point, DisambiguationModel, Lattice};
use glance_model::fusion::{Observation, ObservedMixture, WorldMap};
use glance_model::gauss::{Feature, Hypothesis};
use glance_model::geometry::Pose;
use nalgebra::Vector2;

fn feature(model: &DisambiguationModel, first: &Pose) -> Feature {
    let t = Vector2::new(0.3, 3.0);
    let (ul, ur) = model.rig.project(&first.world_to_camera(&t)).unwrap();
    let tg = model.true_match(first, &t).unwrap();
    let fg = model.false_match(first, &t, true, ul - ur + 4.0).unwrap();
    Feature {
        id: 0,
        hypotheses: vec![
            Hypothesis {
                weight: 0.6,
                position: tg,
            },
            Hypothesis {
                weight: 0.4,
                position: fg,
            },
        ],
        p_none: 0.0,
    }
}

fn bench(c: &mut Criterion) {
    let model = DisambiguationModel::default();
    let first = Pose::new(0.0, 0.0, core::f64::consts::FRAC_PI_2);
    let f = feature(&model, &first);
    let v = Pose::looking_at(Vector2::new(1.8, 0.8), Vector2::new(0.3, 3.0));
    c.bench_function("resolves (2 hypotheses, one viewpoint)", |b| {
        b.iter(|| model.resolves(black_box(&v), black_box(&f), &[]))
    });
    let lattice = Lattice {
        x0: -2.0,
        x1: 2.0,
        y0: -1.0,
        y1: 2.0,
        step: 0.1,
    };
    let poses = lattice.poses_looking_at(&aim_point(&f));
    c.bench_function("search_area (41x31 lattice)", |b| {
        b.iter(|| model.search_area(black_box(&poses), black_box(&f), &[]))
    });
    // One capture of 20 unambiguous segments into a map of 20 features.
    let rig = model.rig;
    let mixtures: Vec<ObservedMixture> = (0..20)
        .map(|k| {
            let p = Vector2::new(-1.0 + 0.1 * k as f64, 3.0 + 0.05 * k as f64);
            let g = model.true_match(&first, &p).unwrap();
            let r = first.rotation();
            let cam = glance_model::gauss::Gaussian2::new(
                first.world_to_camera(&g.mean),
                r.transpose() * g.cov * r,
            );
            ObservedMixture::new([(1.0, cam)])
        })
        .collect();
    let obs = Observation::new(first, mixtures);
    let mut map = WorldMap::new();
    map.fuse(&obs, &rig, &[]);
    c.bench_function("fuse (20 mixtures into 20 features)", |b| {
        b.iter(|| {
            let mut m = map.clone();
            m.fuse(black_box(&obs), &rig, &[])
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
