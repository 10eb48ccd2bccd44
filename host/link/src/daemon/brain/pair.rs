//! Joint association of a gap's two edges (the module docs of
//! [`super`] give the single-edge gate).
//!
//! A capture pose's error moves every point of that capture together, so
//! after the robot has moved, all of a gap's map features can sit a
//! decimetre or more away from where the prior map expects them while the
//! distance between them is known to millimetres. Picking each edge on its
//! own (nearest to its expected place) then readily takes the next edge
//! along the face for one side: a wrong width, with a tight variance. The
//! pair is chosen instead by two terms, each a squared Mahalanobis
//! distance:
//!
//! - **where** the pair is: its midpoint against the prior map's midpoint,
//!   with the hypotheses' world covariances (which carry the pose error)
//!   and the prior edges' covariances ([`super::edge_prior`]), each
//!   quartered;
//! - **what shape** it has: the vector from edge 0 to edge 1 against the
//!   prior map's, with the hypotheses' relative covariances
//!   ([`glance_model::fusion`]) and the prior edges' covariances.
//!
//! Candidates for each edge are the features the single-edge gate admits
//! ([`super::edge_feature`]), each hypothesis of weight at least
//! [`super::EDGE_MIN_WEIGHT`] inside it a candidate position. Among the
//! plausible pairs (sum below [`PAIR_GATE`]) the **narrowest** wins (width
//! along the prior's gap line; ties by the smaller sum): every candidate is
//! a real vertical edge, and the edges on an obstacle's face (texture,
//! shelf bars, the next corner) lie outward of the corner that bounds the
//! gap, so the inner one is the corner, or, when the corner was not seen,
//! an edge seen through the gap: a width too small, never one too large.
//! Nearest to the prior's expectation would prefer whichever edge makes
//! the width nominal. With no plausible pair, the smallest sum.

use glance_model::fusion::{MapFeature, WorldMap};
use glance_model::gauss::{Feature, Gaussian2};

use super::{edge_feature, edge_prior, GapPrior, EDGE_MIN_WEIGHT};

/// χ²(4, 0.99): a pair whose two squared distances sum beyond this is not
/// plausible.
pub const PAIR_GATE: f64 = 13.277;

/// The hypotheses of `mf` (world covariances) with their relative ones,
/// relative to `other`'s anchor when given ([`MapFeature::relative_to`]).
fn tracked<'a>(
    mf: &'a MapFeature,
    other: Option<&MapFeature>,
) -> impl Iterator<Item = (f64, Gaussian2, Gaussian2)> + 'a {
    let relative = other.map_or_else(|| mf.relative(), |o| mf.relative_to(o));
    mf.feature
        .hypotheses
        .clone()
        .into_iter()
        .zip(relative.hypotheses)
        .map(|(w, r)| (w.weight, w.position, r.position))
}

/// Squared Mahalanobis distance of `d` under `cov` (∞ when singular).
fn d2(d: nalgebra::Vector2<f64>, cov: nalgebra::Matrix2<f64>) -> f64 {
    cov.try_inverse()
        .map_or(f64::INFINITY, |i| (d.transpose() * i * d)[(0, 0)])
}

/// The pair score of the module docs for one hypothesis per edge, the
/// prior map expecting the edges at `pa` and `pb` ([`edge_prior`]).
fn score(
    a: &(Gaussian2, Gaussian2),
    b: &(Gaussian2, Gaussian2),
    pa: &Gaussian2,
    pb: &Gaussian2,
) -> f64 {
    let mid = (a.0.mean + b.0.mean) * 0.5 - (pa.mean + pb.mean) * 0.5;
    let mid_cov = (a.0.cov + b.0.cov + pa.cov + pb.cov) * 0.25;
    let shape = (b.0.mean - a.0.mean) - (pb.mean - pa.mean);
    let shape_cov = a.1.cov + b.1.cov + pa.cov + pb.cov;
    d2(mid, mid_cov) + d2(shape, shape_cov)
}

/// The map features bounding `gap` (module docs), each restricted to its
/// in-gate hypotheses as [`super::edge_feature`] gives them; `None` for a
/// side no feature passes the gate for. The two are different features.
pub fn gap_edges(map: &WorldMap, gap: &GapPrior) -> [Option<Feature>; 2] {
    let priors = [edge_prior(gap, 0), edge_prior(gap, 1)];
    let gated = |side: usize| -> Vec<(&MapFeature, Feature)> {
        map.features
            .iter()
            .filter_map(|mf| {
                let kept = edge_feature(std::iter::once(&mf.feature), &priors[side], None)?;
                Some((mf, kept))
            })
            .collect()
    };
    let (left, right) = (gated(0), gated(1));
    // In-gate hypotheses of weight ≥ EDGE_MIN_WEIGHT, with relative covariances.
    let strong = |mf: &MapFeature, kept: &Feature, other: Option<&MapFeature>| {
        tracked(mf, other)
            .filter(|(w, g, _)| {
                *w >= EDGE_MIN_WEIGHT && kept.hypotheses.iter().any(|h| h.position.mean == g.mean)
            })
            .map(|(_, g, r)| (g, r))
            .collect::<Vec<_>>()
    };
    let [pa, pb] = &priors;
    let along = (pb.mean - pa.mean).try_normalize(1e-12);
    // (score, width along the gap line, left, right)
    let mut pairs: Vec<(f64, f64, usize, usize)> = Vec::new();
    for (i, (ma, ka)) in left.iter().enumerate() {
        let ha = strong(ma, ka, None);
        for (j, (mb, kb)) in right.iter().enumerate() {
            if ma.feature.id == mb.feature.id {
                continue;
            }
            // Edge 1 relative to edge 0's anchor.
            let hb = strong(mb, kb, Some(ma));
            for a in &ha {
                for b in &hb {
                    let s = score(a, b, pa, pb);
                    let d = b.0.mean - a.0.mean;
                    let w = along.map_or(d.norm(), |u| d.dot(&u));
                    if s.is_finite() {
                        pairs.push((s, w, i, j));
                    }
                }
            }
        }
    }
    let best = pairs
        .iter()
        .filter(|p| p.0 < PAIR_GATE)
        .min_by(|x, y| x.1.total_cmp(&y.1).then(x.0.total_cmp(&y.0)))
        .or_else(|| pairs.iter().min_by(|x, y| x.0.total_cmp(&y.0)))
        .map(|&(_, _, i, j)| (i, j));
    let relative = |mf: &MapFeature, mut kept: Feature, other: Option<&MapFeature>| {
        let all: Vec<_> = tracked(mf, other).collect();
        for h in &mut kept.hypotheses {
            if let Some((_, _, r)) = all.iter().find(|(_, g, _)| g.mean == h.position.mean) {
                h.position.cov = r.cov;
            }
        }
        kept
    };
    match best {
        Some((i, j)) => [
            Some(relative(left[i].0, left[i].1.clone(), None)),
            Some(relative(right[j].0, right[j].1.clone(), Some(left[i].0))),
        ],
        // No pair: the single-edge choice for each side seen.
        None => {
            let one = |side: usize, list: &[(&MapFeature, Feature)], exclude: Option<u32>| {
                let f = edge_feature(map.features(), &edge_prior(gap, side), exclude)?;
                let (mf, kept) = list.iter().find(|(mf, _)| mf.feature.id == f.id)?;
                Some(relative(mf, kept.clone(), None))
            };
            let a = one(0, &left, None);
            let b = one(1, &right, a.as_ref().map(|f| f.id));
            [a, b]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::brain::{Brain, NoPlan, PriorMap, ViewpointLattice};
    use glance_model::gauss::Hypothesis;
    use glance_model::geometry::Pose;
    use glance_planner::RobotModel;
    use nalgebra::{Matrix2, Vector2};

    fn gap() -> GapPrior {
        GapPrior {
            name: "g".into(),
            edges: [[0.0, 5.0], [0.575, 5.0]],
            route: vec![[0.29, 5.0], [0.29, 8.0]],
        }
    }

    /// A map feature at `x` on the gap line whose world covariance carries a
    /// pose error of σ `pose` m and whose relative one is σ 3 mm.
    fn at(map: &mut WorldMap, x: f64, pose: f64) -> u32 {
        let h = Hypothesis {
            weight: 1.0,
            position: Gaussian2::isotropic(Vector2::new(x, 5.0), pose),
        };
        let id = map.insert(vec![h], None).unwrap();
        let f = map
            .features
            .iter_mut()
            .find(|f| f.feature.id == id)
            .unwrap();
        f.relative_cov = vec![Matrix2::identity() * 0.003f64.powi(2)];
        id
    }

    #[test]
    fn the_pair_follows_the_shape_when_the_pose_moved_everything() {
        // The capture pose's error shifted the map by −0.10 m: the true
        // edges sit at −0.10 and 0.475; a texture edge on the right face
        // (0.165 m further out, shifted too) is the nearer to the right
        // edge's expected place, 0.575.
        let mut map = WorldMap::new();
        let left = at(&mut map, -0.10, 0.14);
        let right = at(&mut map, 0.475, 0.14);
        let texture = at(&mut map, 0.64, 0.14);
        let alone = edge_feature(map.features(), &edge_prior(&gap(), 1), Some(left)).unwrap();
        assert_eq!(
            alone.id, texture,
            "the single-edge choice is the texture edge"
        );
        let [a, b] = gap_edges(&map, &gap());
        assert_eq!(a.as_ref().map(|f| f.id), Some(left));
        assert_eq!(b.as_ref().map(|f| f.id), Some(right));
        // The planner gets the relative covariances.
        let cov = b.unwrap().hypotheses[0].position.cov;
        assert!((cov - Matrix2::identity() * 0.003f64.powi(2)).norm() < 1e-15);
    }

    #[test]
    fn the_inner_of_two_plausible_edges_bounds_the_gap() {
        // A gap narrower than the prior's 0.575 m: its true right corner at
        // 0.52, and a texture edge on the right panel's face 0.06 m
        // outward, at the nominal 0.58. Nearest to the expectation is the
        // texture edge (a nominal width); the inner edge is the corner.
        let mut map = WorldMap::new();
        let left = at(&mut map, 0.0, 0.005);
        let corner = at(&mut map, 0.52, 0.005);
        let texture = at(&mut map, 0.58, 0.005);
        let alone = edge_feature(map.features(), &edge_prior(&gap(), 1), Some(left)).unwrap();
        assert_eq!(alone.id, texture);
        let [a, b] = gap_edges(&map, &gap());
        assert_eq!(a.map(|f| f.id), Some(left));
        assert_eq!(b.map(|f| f.id), Some(corner));
    }

    #[test]
    fn one_side_seen_gives_one_feature_and_a_feature_serves_one_side() {
        let mut map = WorldMap::new();
        let only = at(&mut map, 0.0, 0.01);
        let [a, b] = gap_edges(&map, &gap());
        assert_eq!(a.map(|f| f.id), Some(only));
        assert!(b.is_none());
        assert_eq!(gap_edges(&WorldMap::new(), &gap()), [None, None]);
    }

    fn prior() -> PriorMap {
        PriorMap {
            obstacles: Vec::new(),
            gaps: vec![gap()],
            detour: vec![Vector2::new(-3.0, 5.0), Vector2::new(0.29, 8.0)],
            goal: Vector2::new(0.29, 8.0),
            viewpoints: ViewpointLattice {
                x: [-0.5, 1.0],
                y: [0.0, 3.0],
                spacing: 0.5,
            },
            max_observations: 2,
            robot: RobotModel::default(),
        }
    }

    #[test]
    fn an_unseen_gap_is_planned_from_the_prior_map_when_asked() {
        let mut brain = Brain::new(prior(), glance_model::rig::Rig::default());
        let pose = Pose::new(0.29, 0.0, core::f64::consts::FRAC_PI_2);
        assert_eq!(brain.plan(&pose).err(), Some(NoPlan::NoGapSeen));
        brain.plan_unseen = true;
        let (problem, plan, unseen) = brain.plan(&pose).unwrap();
        assert_eq!(unseen, vec!["g".to_string()]);
        assert_eq!(problem.gaps.len(), 1);
        // Its edges are the prior map's expectations, one hypothesis each.
        for (f, side) in problem.features.iter().zip([0, 1]) {
            assert_eq!(f.hypotheses.len(), 1);
            assert_eq!(f.hypotheses[0].position, edge_prior(&gap(), side));
        }
        // The prior alone does not decide a 0.575 m gap for a 0.55 m robot
        // (σ_w = 0.07 m): the plan never goes through without looking.
        assert!(!matches!(
            plan.root,
            glance_planner::PlanNode::GoThrough { .. }
        ));
    }
}
