//! The decision problem exported as a POMDP for an outside solver: the
//! closed-loop benchmark's `pomcp` policies (docs/closed-loop.md, "POMCP")
//! hand it to POMCP in `pomdp-py` (`scripts/pomcp_peer.py`, which documents
//! the generative model).
//!
//! Everything in it comes from the planner's own [`Tables`] for the same
//! problem: the features' hypothesis weights, each gap's width under every
//! pair of its edges' hypotheses (model.md §4.2), the predicted width
//! measurement variance of a look (§4.3), and the collision-free motion
//! costs with turns (§6.1) between the robot's place and the looks, and the
//! terminal costs (through each gap, the detour) from each of them. Times
//! in seconds, lengths in metres, world frame.
//!
//! The looks are a subset of the branch and bound's candidates: for each
//! undecided gap, the `per_gap` viewpoints with the largest chance of
//! deciding it per second of driving, turning and looking from here (the
//! greedy baseline's score, [`crate::greedy`]). The whole lattice (about a
//! thousand viewpoints per gap) would leave a sampling planner a handful of
//! simulations per action.

use serde::{Deserialize, Serialize};

use crate::greedy::{look_chances, one_look_search};
use crate::plan::{terminal_node, PlanNode};
use crate::problem::PlanningProblem;
use crate::search::{Choice, GapStatus};
use crate::tables::{hyp_index, Tables};
use crate::ModelObservability;

/// Terminal costs (s) from one place.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PomdpTerminals {
    /// Through each gap to the goal.
    pub through: Vec<f64>,
    /// The detour to the goal.
    pub detour: f64,
}

/// A gap of the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PomdpGap {
    /// Indices of its two edges into [`PomdpModel::features`].
    pub features: [usize; 2],
    /// `width[ha][hb] = [mean (m), variance (m²)]` under the edges'
    /// hypotheses `ha`, `hb`.
    pub width: Vec<Vec<[f64; 2]>>,
}

/// A look: drive to a viewpoint, turn to a gap, observe it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PomdpLook {
    /// The gap looked at.
    pub gap: usize,
    /// The viewpoint (m).
    pub viewpoint: [f64; 2],
    /// Predicted width measurement variance (m²) under `(ha, hb)`.
    pub obs_var: Vec<Vec<f64>>,
    /// Time (s) through each gap to the goal from the viewpoint.
    pub through: Vec<f64>,
    /// Time (s) of the detour from the viewpoint.
    pub detour: f64,
    /// Motion time with turns (s) to this look: `motion[0]` from the
    /// robot's place, `motion[1 + j]` from look `j`.
    pub motion: Vec<f64>,
}

/// The decision problem from the robot's place (module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PomdpModel {
    /// Robot width `W` (m): a gap narrower is impassable.
    pub robot_width: f64,
    /// Time of one observation (s).
    pub observation_time: f64,
    /// Observations left.
    pub looks_left: u32,
    /// Hypothesis weights per feature.
    pub features: Vec<Vec<f64>>,
    /// The gaps.
    pub gaps: Vec<PomdpGap>,
    /// Terminal costs from the robot's place.
    pub start: PomdpTerminals,
    /// The looks.
    pub looks: Vec<PomdpLook>,
}

/// A solver's choice, as the peer replies it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PomdpAction {
    /// Look `i` of [`PomdpModel::looks`].
    Look(usize),
    /// Go through gap `g`.
    Through(usize),
    /// The detour.
    Detour,
}

/// The model with the plan nodes that carry out each of its actions.
pub struct PomdpExport {
    /// What the solver is given.
    pub model: PomdpModel,
    looks: Vec<PlanNode>,
    through: Vec<PlanNode>,
    detour: PlanNode,
}

impl PomdpExport {
    /// The plan node that carries out `a` from the robot's place (`None`:
    /// no such look or gap). An `Observe` node has no branches and the
    /// look's motion and observation as its expected cost.
    pub fn node(&self, a: PomdpAction) -> Option<PlanNode> {
        match a {
            PomdpAction::Look(i) => self.looks.get(i).cloned(),
            PomdpAction::Through(g) => self.through.get(g).cloned(),
            PomdpAction::Detour => Some(self.detour.clone()),
        }
    }
}

/// Export `problem` from the robot's place with up to `per_gap` looks per
/// undecided gap (module docs).
pub fn export(problem: &PlanningProblem, per_gap: usize) -> PomdpExport {
    let obs = ModelObservability::for_problem(problem);
    let t = Tables::build(problem, &obs);
    let search = one_look_search(&t, problem);
    let root = search.root();
    let here = root.pos as usize;
    let n_g = t.n_g();
    let through_from =
        |p: usize| -> Vec<f64> { (0..n_g).map(|g| t.through[p * n_g + g]).collect() };
    // Pick the looks: (v, g) by the greedy score from here.
    let mut picked: Vec<(usize, usize)> = Vec::new();
    if problem.max_observations > 0 {
        for g in 0..n_g {
            if search.gap_status(&root, g) != GapStatus::Undecided {
                continue;
            }
            let mut scored: Vec<(f64, usize)> = (0..t.n_v)
                .filter(|&v| t.valid[v * n_g + g])
                .filter_map(|v| {
                    let (p_dec, _) = look_chances(&t, v, g);
                    let look = search.observe_motion(&root, here, v, g) + t.t_obs;
                    (look.is_finite() && look > 0.0).then_some((p_dec / look, v))
                })
                .collect();
            scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            picked.extend(scored.iter().take(per_gap).map(|&(_, v)| (v, g)));
        }
    }
    let heading = |v: usize, g: usize| t.heading[v * n_g + g];
    let looks: Vec<PomdpLook> = picked
        .iter()
        .map(|&(v, g)| {
            let [fa, fb] = t.gap_features[g];
            let obs_var = (0..t.n_hyp[fa])
                .map(|ha| {
                    (0..t.n_hyp[fb])
                        .map(|hb| t.obs_var[hyp_index(n_g, v, g, ha, hb)])
                        .collect()
                })
                .collect();
            let mut motion = vec![search.observe_motion(&root, here, v, g)];
            motion.extend(
                picked
                    .iter()
                    .map(|&(u, k)| t.observe_motion(u, heading(u, k), v, heading(v, g))),
            );
            PomdpLook {
                gap: g,
                viewpoint: [t.pos[v].x, t.pos[v].y],
                obs_var,
                through: through_from(v),
                detour: t.detour[v],
                motion,
            }
        })
        .collect();
    let gaps = t
        .gap_features
        .iter()
        .enumerate()
        .map(|(g, &[fa, fb])| PomdpGap {
            features: [fa, fb],
            width: (0..t.n_hyp[fa])
                .map(|ha| {
                    (0..t.n_hyp[fb])
                        .map(|hb| {
                            let w = t.prior[g][ha * crate::tables::MAX_HYPOTHESES + hb];
                            [w.mean, w.var]
                        })
                        .collect()
                })
                .collect(),
        })
        .collect();
    let look_nodes = picked
        .iter()
        .zip(&looks)
        .map(|(&(v, g), l)| PlanNode::Observe {
            viewpoint: l.viewpoint,
            heading: heading(v, g),
            gap: g,
            name: problem.gaps[g].name.clone(),
            motion_cost: l.motion[0],
            path: t
                .paths
                .polyline(here, v)
                .iter()
                .map(|q| [q.x, q.y])
                .collect(),
            observation_time: t.t_obs,
            expected_cost: l.motion[0] + t.t_obs,
            branches: Vec::new(),
        })
        .collect();
    PomdpExport {
        model: PomdpModel {
            robot_width: t.robot_width,
            observation_time: t.t_obs,
            looks_left: problem.max_observations,
            features: t.weights.clone(),
            gaps,
            start: PomdpTerminals {
                through: through_from(here),
                detour: t.detour[here],
            },
            looks,
        },
        looks: look_nodes,
        through: (0..n_g)
            .map(|g| terminal_node(problem, &t, here, Choice::Through(g)))
            .collect(),
        detour: terminal_node(problem, &t, here, Choice::Detour),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;

    fn fig11() -> PlanningProblem {
        let s = Scene::from_toml_str(include_str!("../../scenes/fig11.toml")).unwrap();
        s.problem().unwrap()
    }

    #[test]
    fn the_model_carries_the_planners_costs_and_priors() {
        let p = fig11();
        let e = export(&p, 4);
        let m = &e.model;
        assert_eq!(m.gaps.len(), p.gaps.len());
        assert_eq!(m.features.len(), p.features.len());
        for (w, f) in m.features.iter().zip(&p.features) {
            assert_eq!(w.len(), f.hypotheses.len());
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        }
        assert!(!m.looks.is_empty(), "fig11 has an undecided gap");
        assert!(m.looks.len() <= 4 * p.gaps.len());
        // The terminal costs from here are the plan nodes' costs.
        let Some(PlanNode::Detour { cost, .. }) = e.node(PomdpAction::Detour) else {
            panic!("no detour node")
        };
        assert_eq!(cost, m.start.detour);
        for (g, c) in m.start.through.iter().enumerate() {
            let Some(PlanNode::GoThrough { cost, gap, .. }) = e.node(PomdpAction::Through(g))
            else {
                panic!("no through node")
            };
            assert_eq!((gap, cost), (g, *c));
        }
        let n = m.looks.len();
        for (i, l) in m.looks.iter().enumerate() {
            assert_eq!(l.motion.len(), n + 1);
            // Staying put costs at most turning on the spot (half a turn).
            assert!(l.motion[1 + i] <= std::f64::consts::PI / (90f64.to_radians()) + 1e-9);
            assert!(l.motion.iter().all(|c| c.is_finite() && *c >= 0.0));
            assert!(l.obs_var.iter().flatten().all(|v| *v > 0.0));
            let Some(PlanNode::Observe {
                motion_cost, gap, ..
            }) = e.node(PomdpAction::Look(i))
            else {
                panic!("no look node")
            };
            assert_eq!((gap, motion_cost), (l.gap, l.motion[0]));
        }
        assert!(e.node(PomdpAction::Look(n)).is_none());
        // The JSON the peer reads round-trips.
        let s = serde_json::to_string(m).unwrap();
        let back: PomdpModel = serde_json::from_str(&s).unwrap();
        assert_eq!(back.looks.len(), n);
        for (a, b) in back.looks.iter().zip(&m.looks) {
            assert_eq!(a.gap, b.gap);
            for (x, y) in a.motion.iter().zip(&b.motion) {
                assert!((x - y).abs() <= 1e-12 * y.abs().max(1.0));
            }
        }
    }

    #[test]
    fn no_looks_when_none_are_left() {
        let mut p = fig11();
        p.max_observations = 0;
        assert!(export(&p, 4).model.looks.is_empty());
    }
}
