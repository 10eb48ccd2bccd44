//! The rig positions fused in sequence with the project's fusion
//! ([`WorldMap::fuse`], model.md §4), and what the evaluation keeps beside
//! the map: which segment rows each feature came from (for its ground
//! truth) and the hypotheses it entered the map with (for the refutation
//! rates).

use std::collections::BTreeMap;

use glance_model::fusion::{FusionReport, Observation, WorldMap};
use glance_model::gauss::{Feature, Gaussian2, CHI2_2_99};
use glance_model::rig::Rig;

use super::geometry::SegmentRows;
use super::truth::{Truth, Verdict};

/// A hypothesis counts toward a feature's ambiguity from this weight on
/// (`ambiguous_*`: more than one such hypothesis).
pub const AMBIGUOUS_WEIGHT: f64 = 0.1;

/// More than one hypothesis of weight ≥ [`AMBIGUOUS_WEIGHT`].
pub fn is_ambiguous(f: &Feature) -> bool {
    f.hypotheses
        .iter()
        .filter(|h| h.weight >= AMBIGUOUS_WEIGHT)
        .count()
        > 1
}

/// The feature restricted to its hypotheses of weight ≥
/// [`AMBIGUOUS_WEIGHT`], renormalised (what the ambiguity is about).
pub fn restricted(f: &Feature) -> Feature {
    let mut r = Feature {
        id: f.id,
        hypotheses: f
            .hypotheses
            .iter()
            .filter(|h| h.weight >= AMBIGUOUS_WEIGHT)
            .copied()
            .collect(),
        p_none: f.p_none,
    };
    r.normalize();
    r
}

/// One rig position's capture in the model's terms.
#[derive(Clone, Debug)]
pub struct PositionObservation {
    /// The pair's left view.
    pub position: usize,
    /// The capture: the rig's pose and one mixture per matched left
    /// segment, camera frame.
    pub observation: Observation,
    /// The segment rows of each mixture (same order).
    pub rows: Vec<SegmentRows>,
    /// The model's rig of this pair (visibility for the update).
    pub rig: Rig,
}

/// What the evaluation knows of a map feature beside the map.
#[derive(Clone, Debug)]
pub struct Track {
    /// The rows of the segment that created it.
    pub rows: SegmentRows,
    /// The position that created it.
    pub position: usize,
    /// The step (0-based) at which it was created.
    pub step: usize,
    /// Its hypotheses when created, with their verdicts.
    pub entered: Vec<(Gaussian2, Verdict)>,
}

/// A map fused position after position, with its tracks.
#[derive(Clone, Debug, Default)]
pub struct FusedMap {
    /// The project's map.
    pub map: WorldMap,
    /// Per feature id.
    pub tracks: BTreeMap<u32, Track>,
    /// Positions fused so far, in order.
    pub positions: Vec<usize>,
}

impl FusedMap {
    /// An empty map.
    pub fn new() -> Self {
        Self::default()
    }

    /// Fuse one position's capture (no obstacles are known: every
    /// hypothesis in the field of view and the disparity range counts as
    /// seen) and track the features it creates.
    pub fn add(&mut self, obs: &PositionObservation, truth: &Truth<'_>) -> FusionReport {
        let step = self.positions.len();
        let before = self.map.features.len();
        let report = self.map.fuse(&obs.observation, &obs.rig, &[]);
        let taken: Vec<usize> = report.associated.iter().map(|a| a.0).collect();
        for mf in &self.map.features[before..] {
            let f = &mf.feature;
            let Some(first) = f.hypotheses.first() else {
                continue;
            };
            // The creating mixture: an unassociated one with this exact
            // world position among its hypotheses (creation copies them).
            let source = obs
                .observation
                .mixtures
                .iter()
                .enumerate()
                .filter(|(i, _)| !taken.contains(i))
                .find(|(_, m)| {
                    obs.observation
                        .world_hypotheses(m)
                        .iter()
                        .any(|h| h.position.mean == first.position.mean)
                })
                .map(|(i, _)| i);
            let Some(rows) = source.and_then(|i| obs.rows.get(i)).copied() else {
                continue;
            };
            let entered = f
                .hypotheses
                .iter()
                .map(|h| (h.position, truth.judge(&rows, &h.position.mean).verdict))
                .collect();
            self.tracks.insert(
                f.id,
                Track {
                    rows,
                    position: obs.position,
                    step,
                    entered,
                },
            );
        }
        self.positions.push(obs.position);
        report
    }

    /// Whether hypothesis `g` (as it entered the map) still has a
    /// descendant in feature `id`: a hypothesis inside its χ²(2, 0.99) gate
    /// (`(μ − μ_g)ᵀ Σ_g⁻¹ (μ − μ_g) < 9.21`; fusion moves a confirmed
    /// hypothesis only inside its own gate, and keeps an unseen one as it
    /// is).
    pub fn survives(&self, id: u32, g: &Gaussian2) -> bool {
        let Some(inv) = g.cov.try_inverse() else {
            return true;
        };
        self.map.feature(id).is_some_and(|mf| {
            mf.feature.hypotheses.iter().any(|h| {
                let d = h.position.mean - g.mean;
                (d.transpose() * inv * d)[(0, 0)] < CHI2_2_99
            })
        })
    }

    /// Features currently ambiguous ([`is_ambiguous`]).
    pub fn ambiguous(&self) -> usize {
        self.map
            .features
            .iter()
            .filter(|f| is_ambiguous(&f.feature))
            .count()
    }
}
