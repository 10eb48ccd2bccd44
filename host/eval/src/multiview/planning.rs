//! The planner on real mixtures: from the first position's map, plan the
//! next look over the other positions as candidate viewpoints, then check
//! the chosen position against its real observation.
//!
//! **Gaps.** Either one gap between two chosen features (ids of the first
//! position's map), or every pair of neighbouring features on a row band
//! of the reference view (features whose segment covers a row of the band,
//! sorted by the `x` of their heaviest hypothesis) that has an ambiguous
//! feature. Each gap is its own planning problem ([`PlanningProblem`],
//! through `from_map`, and [`plan`]; nothing inside the planner is changed):
//!
//! * start and capture pose: the first position's rig;
//! * features: the gap's two, restricted to their hypotheses of weight
//!   ≥ 0.1 (renormalised), world frame;
//! * the gap's route: from the midpoint of the two heaviest hypotheses 1 m
//!   straight on; the detour a fixed cost ten times that route's;
//! * robot width `W`: the middle of the smallest and largest width the
//!   hypothesis pairs give, so that the first look leaves the gap
//!   undecided and looking again is worth its cost; speed and observation
//!   time the planner's defaults;
//! * rig and segment: the problem has one pair of segment heights for
//!   every hypothesis; they span both features' observed rows taken at
//!   each one's nearest hypothesis (a farther hypothesis then covers fewer
//!   rows, as it would, and none falls outside the image), and σ_e² is set
//!   as in [`super::predict`] from the column variances the first pair
//!   measured, the largest needed at any hypothesis (so that the predicted
//!   column variance is nowhere below the measured one);
//! * candidate viewpoints: the other positions; one observation.
//!
//! The planner aims the rig at the gap's midpoint (model.md §6.2) while the
//! real rigs look straight ahead (a turn of a few degrees; the cropped
//! principal columns of the other pairs are another 0.8° at most): the plan
//! is the planner's, the check is the real capture's.
//!
//! **Check.** A plan that observes from position `k` predicts that `k`
//! resolves every ambiguous feature of the gap (that is what makes the
//! candidate valid, model.md §6.2). The capture of `k` fused into the first
//! position's map confirms the plan when each of them is no longer
//! ambiguous.

use nalgebra::Vector2;
use serde::Serialize;

use glance_model::fusion::MapFeature;
use glance_model::gauss::Feature;
use glance_planner::{plan, Detour, Gap, PlanNode, PlannerOptions, PlanningProblem, RobotModel};

use super::geometry::Geometry;
use super::predict::model_at;
use super::sequence::{is_ambiguous, restricted, FusedMap};

/// Which gaps to plan for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GapChoice {
    /// The gap between these two features of the first position's map.
    Features(u32, u32),
    /// Every neighbouring pair on the rows `[v0, v1]` of the reference view.
    Band(u32, u32),
}

/// The default band: every row of the image, so every pair of features
/// neighbouring in `x` is a gap.
pub fn default_band(geometry: &Geometry) -> (u32, u32) {
    (0, geometry.height.saturating_sub(1) as u32)
}

/// One gap's plan and its check.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GapPlan {
    /// The two feature ids.
    pub features: [u32; 2],
    /// The robot width of the problem, m.
    pub robot_width: f64,
    /// The plan's first action: `observe`, `go_through` or `detour`.
    pub action: String,
    /// The position it observes from.
    pub chosen: Option<usize>,
    /// Expected cost of the plan, s.
    pub expected_cost: f64,
    /// The gap's ambiguous features, which the chosen viewpoint is
    /// predicted to resolve.
    pub predicted: Vec<u32>,
    /// Those of them the real capture resolved.
    pub resolved: Vec<u32>,
    /// Those of them the real capture did not see again (no mixture
    /// associated).
    pub not_seen_again: Vec<u32>,
    /// Whether every predicted one was resolved (`None` without an
    /// observation).
    pub confirmed: Option<bool>,
    /// Why no plan was made (an invalid problem), if so.
    pub error: Option<String>,
}

/// Every gap's plan.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Planning {
    /// The band (rows) when gaps came from one.
    pub band: Option<(u32, u32)>,
    /// Per gap.
    pub gaps: Vec<GapPlan>,
    /// Plans that observe.
    pub observe: usize,
    /// Of those, the ones the real capture confirmed.
    pub confirmed: usize,
    /// Of the unconfirmed ones, those where a predicted feature was not
    /// seen again by the capture.
    pub unconfirmed_not_seen_again: usize,
}

/// The gaps of `choice` in `first` (module docs).
pub fn gaps(first: &FusedMap, choice: GapChoice) -> Result<Vec<[u32; 2]>, String> {
    match choice {
        GapChoice::Features(a, b) => {
            for id in [a, b] {
                if first.map.feature(id).is_none() {
                    return Err(format!(
                        "--gap: the first position's map has no feature {id} (ids 0..{})",
                        first.map.features.len()
                    ));
                }
            }
            if a == b {
                return Err("--gap: a gap needs two different features".into());
            }
            Ok(vec![[a, b]])
        }
        GapChoice::Band(v0, v1) => {
            let mut on: Vec<(f64, u32, bool)> = first
                .map
                .features
                .iter()
                .filter_map(|mf| {
                    let t = first.tracks.get(&mf.feature.id)?;
                    let x = mf.feature.best()?.position.mean.x;
                    (t.rows.v_top <= v1 && t.rows.v_bot >= v0).then_some((
                        x,
                        mf.feature.id,
                        is_ambiguous(&mf.feature),
                    ))
                })
                .collect();
            on.sort_by(|a, b| a.0.total_cmp(&b.0));
            Ok(on
                .windows(2)
                .filter(|w| w[0].2 || w[1].2)
                .map(|w| [w[0].1, w[1].1])
                .collect())
        }
    }
}

/// The smallest and largest distance between the hypotheses of `a` and
/// `b`, m.
fn width_range(a: &Feature, b: &Feature) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = 0.0f64;
    for ha in &a.hypotheses {
        for hb in &b.hypotheses {
            let w = (ha.position.mean - hb.position.mean).norm();
            lo = lo.min(w);
            hi = hi.max(w);
        }
    }
    (lo, hi)
}

/// The planning problem of gap `[a, b]` (module docs).
pub fn problem(
    first: &FusedMap,
    geometry: &Geometry,
    candidates: &[usize],
    gap: [u32; 2],
) -> Result<PlanningProblem, String> {
    let start = first
        .positions
        .first()
        .copied()
        .unwrap_or(geometry.reference);
    let mut rig = geometry.rig(start);
    let mut feats = Vec::new();
    let mut heights = (f64::INFINITY, f64::NEG_INFINITY);
    for id in gap {
        let mf = first
            .map
            .feature(id)
            .ok_or_else(|| format!("no feature {id}"))?;
        let track = first
            .tracks
            .get(&id)
            .ok_or_else(|| format!("feature {id} has no segment rows"))?;
        let f = restricted(&mf.feature);
        // The heights of the observed rows at the nearest hypothesis: a
        // farther one then covers fewer rows, none falls outside the image.
        let nearest = f
            .hypotheses
            .iter()
            .map(|h| h.position.mean.y)
            .fold(f64::INFINITY, f64::min);
        let m = model_at(geometry, start, &track.rows, nearest);
        heights = (heights.0.min(m.z_bottom), heights.1.max(m.z_top));
        feats.push((f, track.rows.column_var));
    }
    // σ_e² so that σ_e² / n is at least the measured column variance at
    // every hypothesis of both features.
    rig.sigma_e2 = feats
        .iter()
        .flat_map(|(f, var)| {
            f.hypotheses.iter().map(move |h| {
                let n = rig.expected_rows(h.position.mean.y, heights.0, heights.1);
                var * n.max(1.0)
            })
        })
        .fold(1e-12, f64::max);
    let (lo, hi) = width_range(&feats[0].0, &feats[1].0);
    let tops: Vec<Vector2<f64>> = feats
        .iter()
        .filter_map(|(f, _)| f.best().map(|h| h.position.mean))
        .collect();
    let mid = tops.iter().sum::<Vector2<f64>>() / tops.len().max(1) as f64;
    let robot = RobotModel {
        width: 0.5 * (lo + hi),
        ..RobotModel::default()
    };
    let pose = geometry.pose(start);
    let route = vec![mid, mid + Vector2::new(0.0, 1.0)];
    let route_cost = ((mid - pose.position()).norm() + 1.0) / robot.speed;
    let viewpoints = candidates
        .iter()
        .map(|&k| geometry.pose(k).position())
        .collect();
    let mut p = PlanningProblem::from_map(
        pose,
        feats.into_iter().map(|(f, _)| f).collect(),
        vec![Gap {
            name: format!("{}–{}", gap[0], gap[1]),
            features: gap,
            route,
        }],
        Detour::Cost(10.0 * route_cost),
        robot,
        rig,
        viewpoints,
        1,
    )
    .map_err(|e| e.to_string())?;
    p.segment = heights;
    p.validate().map_err(|e| e.to_string())?;
    Ok(p)
}

/// Plan every gap of `choice` and check each plan that observes against
/// `observed` (the first map with one other position fused,
/// [`super::predict::pairwise`]).
pub fn plan_gaps(
    first: &FusedMap,
    observed: &[(usize, FusedMap)],
    geometry: &Geometry,
    choice: GapChoice,
) -> Result<Planning, String> {
    let candidates: Vec<usize> = observed.iter().map(|(k, _)| *k).collect();
    let mut out = Planning {
        band: match choice {
            GapChoice::Band(a, b) => Some((a, b)),
            GapChoice::Features(..) => None,
        },
        ..Planning::default()
    };
    for gap in gaps(first, choice)? {
        let mut g = GapPlan {
            features: gap,
            robot_width: 0.0,
            action: String::new(),
            chosen: None,
            expected_cost: 0.0,
            predicted: Vec::new(),
            resolved: Vec::new(),
            not_seen_again: Vec::new(),
            confirmed: None,
            error: None,
        };
        let problem = match problem(first, geometry, &candidates, gap) {
            Ok(p) => p,
            Err(e) => {
                g.error = Some(e);
                out.gaps.push(g);
                continue;
            }
        };
        g.robot_width = problem.robot.width;
        let result = plan(&problem, &PlannerOptions::default());
        g.expected_cost = result.expected_cost;
        g.action = match &result.root {
            PlanNode::Observe { viewpoint, .. } => {
                let chosen = candidates.iter().copied().min_by(|a, b| {
                    let d = |k: usize| (geometry.pose(k).x - viewpoint[0]).abs();
                    d(*a).total_cmp(&d(*b))
                });
                g.chosen = chosen;
                "observe"
            }
            PlanNode::GoThrough { .. } => "go_through",
            PlanNode::Detour { .. } => "detour",
        }
        .to_string();
        if let Some(k) = g.chosen {
            g.predicted = problem
                .features
                .iter()
                .filter(|f| f.is_ambiguous())
                .map(|f| f.id)
                .collect();
            let after = observed.iter().find(|(p, _)| *p == k).map(|(_, m)| m);
            // The predicted features whose state after the capture passes `test`.
            let those = |test: &dyn Fn(Option<&MapFeature>) -> bool| -> Vec<u32> {
                g.predicted
                    .iter()
                    .copied()
                    .filter(|id| test(after.and_then(|m| m.map.feature(*id))))
                    .collect()
            };
            g.resolved = those(&|f| f.is_some_and(|f| !is_ambiguous(&f.feature)));
            g.not_seen_again = those(&|f| f.is_none_or(|f| f.observations <= 1));
            let ok = g.resolved.len() == g.predicted.len();
            g.confirmed = Some(ok);
            out.observe += 1;
            out.confirmed += usize::from(ok);
            out.unconfirmed_not_seen_again += usize::from(!ok && !g.not_seen_again.is_empty());
        }
        out.gaps.push(g);
    }
    Ok(out)
}
