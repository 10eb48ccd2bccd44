//! The disambiguation model's predictions from the first position, checked
//! against the real observations (paper §3.4, eq. 4; model.md §5).
//!
//! For every feature ambiguous after the first position (more than one
//! hypothesis of weight ≥ 0.1; the check takes those hypotheses) and every
//! other position `k`, the model predicts whether the rig at `k` (its pose,
//! the uncropped rig of [`super::geometry`]) resolves it ([`resolves`]):
//! every hypothesis visible and, taken as the true one in turn, the worst
//! repeated false match of the four cases farther than χ²(2, 0.99) from
//! every other hypothesis ([`DisambiguationModel::resolves_pair`]).
//!
//! Two inputs of the model are taken from what the first pair measured
//! rather than from the map's defaults:
//!
//! * **rows**: the rigs move along `x` only, so a segment covers the same
//!   image rows from every position, whichever hypothesis is true. The
//!   model derives the rows from segment heights at the true position's
//!   depth; the heights used for hypothesis `T` are those that give the
//!   observed rows at `T`'s depth (the map keeps one pair of heights,
//!   from the heaviest hypothesis, which puts the rows of a much nearer or
//!   farther `T` outside the image);
//! * **column variance**: real edges carry the correlated term `corr_var`
//!   (model.md §2.4.2) that the model's `σ_e² / n` does not; σ_e² is set to
//!   the variance the pair measured for the segment's top hypothesis times
//!   its rows, so `σ_e² / n` gives that variance back.
//!
//! Then the position is really observed: its capture fused into the map of
//! the first position alone. The feature is *resolved* when it is no
//! longer ambiguous. Each (feature, position) pair falls in one cell of the
//! confusion matrix.

use serde::Serialize;

use glance_model::disambiguation::DisambiguationModel;
use glance_model::fusion::ObservedSegment;
use glance_model::gauss::Feature;
use glance_model::visibility::is_visible;

use super::geometry::{Geometry, SegmentRows};
use super::sequence::{is_ambiguous, restricted, FusedMap, PositionObservation};
use super::truth::{Truth, Verdict};

/// Predicted-resolves against actually-resolved.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Confusion {
    /// Predicted to resolve, and resolved.
    pub predicted_and_resolved: usize,
    /// Predicted to resolve, still ambiguous.
    pub predicted_not_resolved: usize,
    /// Not predicted, resolved anyway.
    pub not_predicted_resolved: usize,
    /// Neither predicted nor resolved.
    pub neither: usize,
}

impl Confusion {
    /// Count one case.
    pub fn add(&mut self, predicted: bool, resolved: bool) {
        match (predicted, resolved) {
            (true, true) => self.predicted_and_resolved += 1,
            (true, false) => self.predicted_not_resolved += 1,
            (false, true) => self.not_predicted_resolved += 1,
            (false, false) => self.neither += 1,
        }
    }

    /// Cases counted.
    pub fn total(&self) -> usize {
        self.predicted_and_resolved
            + self.predicted_not_resolved
            + self.not_predicted_resolved
            + self.neither
    }

    /// Fraction of cases where the prediction was right.
    pub fn agreement(&self) -> Option<f64> {
        let t = self.total();
        (t > 0).then(|| (self.predicted_and_resolved + self.neither) as f64 / t as f64)
    }
}

/// One ambiguous feature's predictions and outcomes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FeaturePrediction {
    /// Feature id in the first position's map.
    pub id: u32,
    /// World position (m) of its heaviest hypothesis.
    pub at: [f64; 2],
    /// Hypotheses of weight ≥ 0.1.
    pub hypotheses: usize,
    /// Per other position: `(position, predicted, resolved, the remaining
    /// heaviest hypothesis is true)`.
    pub outcomes: Vec<(usize, bool, bool, bool)>,
}

/// The predictions of one run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Prediction {
    /// Every (feature, position) case.
    pub confusion: Confusion,
    /// By position: `(position, its cases)`.
    pub by_position: Vec<(usize, Confusion)>,
    /// The cases where the position's capture was associated with the
    /// feature (the feature was seen again).
    pub reobserved: Confusion,
    /// Cases where it was not (no mixture of the capture gated with any of
    /// the feature's hypotheses; fusion leaves the feature as it was).
    pub not_reobserved: usize,
    /// Of those, the features without a true hypothesis (their capture
    /// finds the real segment elsewhere and gates with none of them).
    pub not_reobserved_without_true: usize,
    /// Of the resolved cases, how many kept a true heaviest hypothesis.
    pub resolved_to_true: usize,
    /// Of the resolved cases, how many kept one that is not true (false, or
    /// without ground truth).
    pub resolved_to_other: usize,
    /// Every ambiguous feature.
    pub features: Vec<FeaturePrediction>,
}

/// The check from position `k` for a segment with `rows` taken to stand
/// at depth `depth` (m): the segment heights that give its observed rows at
/// that depth ([`ObservedSegment::heights`]; the positions move along `x`
/// only, so the segment covers the same rows from every one of them), and
/// σ_e² = the measured column variance times those rows (module docs).
pub fn model_at(
    geometry: &Geometry,
    k: usize,
    rows: &SegmentRows,
    depth: f64,
) -> DisambiguationModel {
    let rig = geometry.rig(k);
    let seg = ObservedSegment {
        v_top: f64::from(rows.v_top),
        v_bottom: f64::from(rows.v_bot),
        column: 0.0,
        slope: rows.slope,
        contrast: 0.0,
    };
    let heights = seg.heights(&rig, depth);
    let mut model = DisambiguationModel::with_heights(rig, heights);
    let n = rig.expected_rows(depth, heights.0, heights.1).max(1.0);
    model.rig.sigma_e2 = (rows.column_var * n).max(1e-12);
    model
}

/// Whether position `k` resolves `feature` (a segment with `rows`): every
/// hypothesis taken as the true one `T` in turn, with the check of
/// [`model_at`] at `T`'s depth, against every other as the false one
/// ([`DisambiguationModel::resolves_pair`]: both visible, every case's
/// minimum of eq. 4 above χ²(2, 0.99)). A feature of one hypothesis is
/// resolved when it is visible.
pub fn resolves(geometry: &Geometry, k: usize, rows: &SegmentRows, feature: &Feature) -> bool {
    let pose = geometry.pose(k);
    let hs = &feature.hypotheses;
    if hs.len() < 2 {
        let rig = geometry.rig(k);
        return hs
            .iter()
            .all(|h| is_visible(&rig, &pose, &h.position.mean, &[]));
    }
    hs.iter().enumerate().all(|(i, t)| {
        let model = model_at(geometry, k, rows, t.position.mean.y - pose.y);
        hs.iter()
            .enumerate()
            .all(|(j, f)| i == j || model.resolves_pair(&pose, &t.position.mean, &f.position, &[]))
    })
}

/// The map of `first` with each other position of `observations` fused
/// into it alone: `(position, map)`.
pub fn pairwise(
    first: &FusedMap,
    observations: &[PositionObservation],
    truth: &Truth<'_>,
) -> Vec<(usize, FusedMap)> {
    let start = first.positions.first().copied();
    observations
        .iter()
        .filter(|o| Some(o.position) != start)
        .map(|o| {
            let mut m = first.clone();
            m.add(o, truth);
            (o.position, m)
        })
        .collect()
}

/// Predict from `first` (the map of the first position) and compare with
/// `observed` ([`pairwise`]) (module docs).
pub fn predict(
    first: &FusedMap,
    observed: &[(usize, FusedMap)],
    geometry: &Geometry,
    truth: &Truth<'_>,
) -> Prediction {
    let mut out = Prediction {
        by_position: observed
            .iter()
            .map(|(k, _)| (*k, Confusion::default()))
            .collect(),
        ..Prediction::default()
    };
    for mf in first
        .map
        .features
        .iter()
        .filter(|f| is_ambiguous(&f.feature))
    {
        let id = mf.feature.id;
        let Some(track) = first.tracks.get(&id) else {
            continue;
        };
        let feature = restricted(&mf.feature);
        let at = mf
            .feature
            .best()
            .map_or([0.0; 2], |h| [h.position.mean.x, h.position.mean.y]);
        let has_true = mf
            .feature
            .hypotheses
            .iter()
            .any(|h| truth.judge(&track.rows, &h.position.mean).verdict == Verdict::True);
        let mut outcomes = Vec::new();
        for (i, (k, map)) in observed.iter().enumerate() {
            let k = *k;
            let predicted = resolves(geometry, k, &track.rows, &feature);
            let after = map.map.feature(id);
            let resolved = after.is_some_and(|f| !is_ambiguous(&f.feature));
            let seen_again = after.is_some_and(|f| f.observations > mf.observations);
            let top_true = after.and_then(|f| f.feature.best()).is_some_and(|h| {
                truth.judge(&track.rows, &h.position.mean).verdict == Verdict::True
            });
            out.confusion.add(predicted, resolved);
            if seen_again {
                out.reobserved.add(predicted, resolved);
            } else {
                out.not_reobserved += 1;
                out.not_reobserved_without_true += usize::from(!has_true);
            }
            if let Some((_, c)) = out.by_position.get_mut(i) {
                c.add(predicted, resolved);
            }
            if resolved {
                if top_true {
                    out.resolved_to_true += 1;
                } else {
                    out.resolved_to_other += 1;
                }
            }
            outcomes.push((k, predicted, resolved, top_true));
        }
        out.features.push(FeaturePrediction {
            id,
            at,
            hypotheses: feature.hypotheses.len(),
            outcomes,
        });
    }
    out
}
