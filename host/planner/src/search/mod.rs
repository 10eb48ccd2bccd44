//! The AND/OR search: the recurrence of model.md §6 with branch and bound.
//!
//! * An OR node is a [`State`] at a position: choose a terminal action (go
//!   through a gap known passable, or the detour) or an observation
//!   `(viewpoint, target gap)`.
//! * An AND node is an observation: branch over the joint hypotheses of the
//!   ambiguous features it resolves (with their weights), then over the
//!   eq. 5 outcome of the target's width: passable, impassable, or
//!   undecided — the undecided band discretised into equal-probability
//!   slices represented by their conditional means ([`undecided_nodes`]).
//! * Lower bounds ([`Search::state_bound`], [`Search::candidate_bound`]): the
//!   assumption of perfect sensor information, see `docs/planner.md`.
//!
//! Two facts about eq. 5 the bounds use, for an undecided prior
//! `N(w₀, σ₀²)` (`|w₀ − W| ≤ 3σ₀`): with `σ₀ = 1`, `t = σ_obs²`,
//! `a = w₀ − W`, `P_passable = 1 − Φ(z)` with `z = 3√t − a√(1+t)`, and
//! `dz/dt = 3/(2√t) − a/(2√(1+t)) > 0` because `a < 3`: the passable
//! probability falls as the observation gets worse (likewise
//! `P_impassable`), so the best viewpoint of a cell caps it. And
//! `P_passable ≤ P(w > W)`, the perfect-sensor value (`t → 0`).

mod bounds;
mod expand;
mod outcome;
mod parallel;
mod recurrence;

use std::time::Instant;

use rustc_hash::FxHashMap;

use crate::tables::{hyp_index, Pos, Tables, MAX_FEATURES, MAX_GAPS, MAX_HYPOTHESES};
use glance_model::width::{normal_cdf, outcome, Outcome, Width};

use bounds::TargetCombo;
use outcome::{last_cap, passable};
pub use outcome::{normal_quantile, pass_cap, undecided_nodes, upper_slice_caps, PHI3};

/// "Not resolved yet" in [`State::resolved`].
pub const UNRESOLVED: u8 = u8::MAX;

/// The chance constraint of going through a gap (model.md §6.10): the
/// probability that its width is unknown (an edge none of its hypotheses)
/// may be at most the risk the 3σ rule of eq. 5 accepts, `1 − Φ(3)`.
pub const UNKNOWN_RISK: f64 = 1.0 - PHI3;

/// What is known about one gap's width.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GapKnow {
    /// Never measured: its width follows from the hypotheses of its features.
    Unmeasured,
    /// Known passable.
    Passable,
    /// Known impassable.
    Impassable,
    /// Measured and still undecided: posterior mean and variance (f64 bits).
    Measured(u64, u64),
}

/// Status of a gap in a state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GapStatus {
    /// Known passable: going through it is a terminal action.
    Passable,
    /// Known impassable.
    Impassable,
    /// Worth observing.
    Undecided,
}

/// An OR node: where the robot is and what it knows.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct State {
    /// Position (viewpoint index, or `n_v` for the start).
    pub pos: u32,
    /// Observations still allowed.
    pub obs_left: u8,
    /// Per feature: the hypothesis known true, or [`UNRESOLVED`].
    pub resolved: [u8; MAX_FEATURES],
    /// Per gap: what is known of its width.
    pub gaps: [GapKnow; MAX_GAPS],
    /// The gap the rig looked at last from `pos` (its heading there), or
    /// [`UNRESOLVED`] at the start (the start heading).
    pub look: u8,
    /// Features whose "none of these" a look has settled (bit per feature,
    /// model.md §6.10); only features with `p_none > 0` are ever set.
    pub settled_none: u32,
}

/// One world of the lower bound: a joint hypothesis with its weight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct World {
    /// Probability of this world.
    pub weight: f64,
    /// Gaps passable in it (bit per gap).
    pub direct: u8,
    /// Gaps undecided in it, reachable after one more observation.
    pub plus_t: u8,
    /// Per undecided gap: an upper bound `q = min(1, P*/Φ(3))` on the
    /// probability that any policy ever finds it passable, where `P*` is
    /// the perfect-sensor probability `P(w > W)` in this world.
    pub q: [f64; MAX_GAPS],
}

/// Which edge of an AND node a child is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OutcomeKind {
    /// The gap will be known passable.
    Passable,
    /// Known impassable.
    Impassable,
    /// Undecided, slice `k` of `n` with posterior mean `mean` (m).
    Undecided {
        /// Slice index.
        k: usize,
        /// Number of slices.
        n: usize,
        /// Posterior mean of the width in this slice (m).
        mean: f64,
    },
    /// The width was decided by the hypotheses alone (no width branching).
    Settled(bool),
    /// An edge of the gap is none of its hypotheses (model.md §6.10): the
    /// gap's width is unknown and counts as impassable.
    Unknown,
}

/// One child of an AND node.
#[derive(Clone, Debug)]
pub struct Child {
    /// Probability of this child given the observation.
    pub prob: f64,
    /// Hypotheses resolved on this edge: (feature index, hypothesis index).
    pub hypotheses: Vec<(usize, usize)>,
    /// Width outcome.
    pub outcome: OutcomeKind,
    /// The state after the observation.
    pub state: State,
}

/// The chosen action at an OR node.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Choice {
    /// Go through gap `g`.
    Through(usize),
    /// Take the detour.
    Detour,
    /// Move to viewpoint `v` and observe gap `g`.
    Observe(usize, usize),
}

/// Memoised result of an OR node.
#[derive(Clone, Copy, Debug)]
enum Memo {
    /// Exact optimal value (or, after a budget ran out, the value of the
    /// stored choice).
    Exact(f64, Choice),
    /// The value is at least this.
    AtLeast(f64),
}

/// Result of evaluating a node under a cut-off.
#[derive(Clone, Copy, Debug)]
struct Val {
    value: f64,
    exact: bool,
}

/// Per-depth counters (depth 0 = the next observation).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Stats {
    /// Candidates `(viewpoint, target)` considered at OR nodes, per depth.
    pub candidates_by_depth: Vec<u64>,
    /// Candidates eliminated by their lower bound without expansion, per depth.
    pub pruned_by_depth: Vec<u64>,
    /// Fraction pruned per depth (`pruned / candidates`, 0 when none).
    pub pruned_fraction_by_depth: Vec<f64>,
    /// OR nodes expanded (candidates enumerated).
    pub nodes_expanded: u64,
    /// OR nodes answered from the memo.
    pub memo_hits: u64,
    /// AND nodes (observations) whose expectation was evaluated.
    pub and_nodes: u64,
    /// Full candidate lower bounds computed.
    pub bounds_computed: u64,
    /// model.md §5 disambiguation checks run (each memoised per viewpoint,
    /// target and feature, computed only when the search asks).
    pub resolve_checks: u64,
    /// Bounds found above the exact value of their candidate (only counted
    /// with `check_bounds`; must stay 0).
    pub bound_violations: u64,
    /// Largest `bound − exact` seen with `check_bounds` (≤ 0 when admissible).
    pub max_bound_excess: f64,
    /// Wall time, milliseconds.
    pub wall_ms: f64,
}

/// Search options (see [`super::PlannerOptions`]).
#[derive(Clone, Copy, Debug)]
pub struct SearchConfig {
    /// Pruning off: every candidate evaluated exactly.
    pub exhaustive: bool,
    /// Undecided slices per AND node.
    pub undecided_nodes: usize,
    /// Stop expanding at this instant.
    pub deadline: Option<Instant>,
    /// Compare every candidate's bound with its exact value (exhaustive only).
    pub check_bounds: bool,
}

/// The search engine over precomputed [`Tables`].
pub struct Search<'a> {
    /// Precomputed tables.
    pub t: &'a Tables<'a>,
    cfg: SearchConfig,
    memo: FxHashMap<State, Memo>,
    slice_cache: std::cell::RefCell<FxHashMap<usize, Vec<f64>>>,
    caps_buf: std::cell::RefCell<Vec<f64>>,
    /// The last exact slice caps of a measured target: key (posterior mean
    /// and variance bits, table index, slices).
    #[allow(clippy::type_complexity)]
    last_caps: std::cell::RefCell<Option<((u64, u64, usize, usize), Vec<f64>)>>,
    /// An upper bound of the root's value known beforehand (a policy's
    /// value with one observation fewer), a relative 10⁻⁹ above it: the
    /// root's cut-off starts there ([`Self::solve_threads`]).
    root_cap: f64,
    /// Counters.
    pub stats: Stats,
    /// Set when the deadline passed: results are feasible, not proven optimal.
    pub timed_out: bool,
    max_obs: usize,
    ticks: u32,
    /// A state kept whatever the memo policy (see `remember`).
    memo_top: Option<State>,
}

/// Joint hypotheses of the features in `mask` (bit i = feature i), skipping
/// zero weights: calls `f(weight, assignment)` with `(feature, hypothesis)`.
fn for_each_combo(t: &Tables, mask: u32, mut f: impl FnMut(f64, &[(usize, usize)])) {
    let mut feats = [0usize; MAX_FEATURES];
    let mut nf = 0;
    for i in 0..t.n_hyp.len() {
        if mask & (1 << i) != 0 {
            feats[nf] = i;
            nf += 1;
        }
    }
    let mut idx = [0usize; MAX_FEATURES];
    let mut assign = [(0usize, 0usize); MAX_FEATURES];
    loop {
        let mut w = 1.0;
        for k in 0..nf {
            w *= t.weights[feats[k]][idx[k]];
            assign[k] = (feats[k], idx[k]);
        }
        if w > 0.0 {
            f(w, &assign[..nf]);
        }
        // Odometer.
        let mut k = 0;
        loop {
            if k == nf {
                return;
            }
            idx[k] += 1;
            if idx[k] < t.n_hyp[feats[k]] {
                break;
            }
            idx[k] = 0;
            k += 1;
        }
    }
}

impl<'a> Search<'a> {
    /// A search over `t` allowing `max_obs` observations.
    pub fn new(t: &'a Tables<'a>, cfg: SearchConfig, max_obs: usize) -> Self {
        let d = max_obs.max(1);
        Self {
            t,
            cfg,
            memo: FxHashMap::default(),
            slice_cache: std::cell::RefCell::new(FxHashMap::default()),
            caps_buf: std::cell::RefCell::new(Vec::new()),
            last_caps: std::cell::RefCell::new(None),
            root_cap: f64::INFINITY,
            stats: Stats {
                candidates_by_depth: vec![0; d],
                pruned_by_depth: vec![0; d],
                pruned_fraction_by_depth: vec![0.0; d],
                ..Stats::default()
            },
            timed_out: false,
            max_obs,
            ticks: 0,
            memo_top: None,
        }
    }

    /// The root state at the start.
    pub fn root(&self) -> State {
        State {
            pos: self.t.n_v as u32,
            obs_left: self.max_obs.min(u8::MAX as usize) as u8,
            resolved: [UNRESOLVED; MAX_FEATURES],
            gaps: [GapKnow::Unmeasured; MAX_GAPS],
            look: UNRESOLVED,
            settled_none: 0,
        }
    }

    /// Heading (rad) of the rig in state `s`.
    pub fn heading_of(&self, s: &State) -> f64 {
        if s.look == UNRESOLVED {
            self.t.start_heading
        } else {
            self.t.heading[s.pos as usize * self.t.n_g() + s.look as usize]
        }
    }

    /// Motion time (s) of observing gap `g` from viewpoint `v` in state
    /// `s` from position `p`: the drive plus the turns
    /// ([`Tables::observe_motion`]).
    pub fn observe_motion(&self, s: &State, p: Pos, v: usize, g: usize) -> f64 {
        self.t.observe_motion(
            p,
            self.heading_of(s),
            v,
            self.t.heading[v * self.t.n_g() + g],
        )
    }

    /// Eq. 5 outcome of observing width `w` with observation variance
    /// `obs_var` (m²).
    #[inline]
    pub(crate) fn outcome_of(&self, w: &Width, obs_var: f64) -> Outcome {
        outcome(w, obs_var, self.t.robot_width)
    }

    fn through(&self, p: Pos, g: usize) -> f64 {
        self.t.through[p * self.t.n_g() + g]
    }

    /// Mask of the still-ambiguous features.
    fn unresolved_mask(&self, s: &State) -> u32 {
        let mut m = 0;
        for (i, &n) in self.t.n_hyp.iter().enumerate() {
            if n > 1 && s.resolved[i] == UNRESOLVED {
                m |= 1 << i;
            }
        }
        m
    }

    /// Hypothesis of feature `f` in `s`, if fixed (resolved or unique).
    fn hyp_of(&self, s: &State, f: usize) -> Option<usize> {
        if s.resolved[f] != UNRESOLVED {
            Some(s.resolved[f] as usize)
        } else if self.t.n_hyp[f] == 1 {
            Some(0)
        } else {
            None
        }
    }

    /// The features of gap `g` whose "none of these" is still open in `s`
    /// (`p_none > 0`, not settled by a look), as a bit mask.
    pub fn open_none(&self, s: &State, g: usize) -> u32 {
        let mut m = 0;
        for f in self.t.gap_features[g] {
            if self.t.p_none[f] > 0.0 && s.settled_none & (1 << f) == 0 {
                m |= 1 << f;
            }
        }
        m
    }

    /// The probability that gap `g`'s width is unknown in `s`:
    /// `1 − Π (1 − p_none)` over its features still open
    /// ([`Self::open_none`]); 0 when none is.
    pub fn unknown_chance(&self, s: &State, g: usize) -> f64 {
        let open = self.open_none(s, g);
        if open == 0 {
            return 0.0;
        }
        let mut known = 1.0;
        for f in self.t.gap_features[g] {
            if open & (1 << f) != 0 {
                known *= 1.0 - self.t.p_none[f];
            }
        }
        1.0 - known
    }

    /// Status of gap `g` in `s` (known passable only when passable under
    /// every remaining hypothesis of its features and within the chance
    /// constraint [`UNKNOWN_RISK`] on an unknown edge).
    pub fn gap_status(&self, s: &State, g: usize) -> GapStatus {
        match s.gaps[g] {
            GapKnow::Passable => GapStatus::Passable,
            GapKnow::Impassable => GapStatus::Impassable,
            GapKnow::Measured(..) => GapStatus::Undecided,
            GapKnow::Unmeasured => {
                let [fa, fb] = self.t.gap_features[g];
                let ra = match self.hyp_of(s, fa) {
                    Some(h) => h..h + 1,
                    None => 0..self.t.n_hyp[fa],
                };
                let rb = match self.hyp_of(s, fb) {
                    Some(h) => h..h + 1,
                    None => 0..self.t.n_hyp[fb],
                };
                let (mut all_pass, mut all_imp) = (true, true);
                for ha in ra {
                    if self.t.weights[fa][ha] <= 0.0 {
                        continue;
                    }
                    for hb in rb.clone() {
                        if self.t.weights[fb][hb] <= 0.0 {
                            continue;
                        }
                        match self.t.decided(&self.t.prior[g][ha * MAX_HYPOTHESES + hb]) {
                            Some(true) => all_imp = false,
                            Some(false) => all_pass = false,
                            None => {
                                all_pass = false;
                                all_imp = false;
                            }
                        }
                    }
                }
                if all_pass && self.unknown_chance(s, g) > UNKNOWN_RISK {
                    // Passable by its hypotheses, but an edge may be none
                    // of them: not driven blind, worth a look.
                    GapStatus::Undecided
                } else if all_pass {
                    GapStatus::Passable
                } else if all_imp {
                    GapStatus::Impassable
                } else {
                    GapStatus::Undecided
                }
            }
        }
    }

    /// The best terminal action available now and its cost (s).
    pub fn best_terminal(&self, s: &State, p: Pos) -> (f64, Choice) {
        let mut best = (self.t.detour[p], Choice::Detour);
        for g in 0..self.t.n_g() {
            if self.gap_status(s, g) == GapStatus::Passable {
                let c = self.through(p, g);
                if c < best.0 {
                    best = (c, Choice::Through(g));
                }
            }
        }
        best
    }

    /// Clairvoyant bound at `p` (s): the cheapest terminal that could ever be
    /// taken, ignoring the observations it would need. Satisfies the
    /// triangle inequality in `p`.
    fn clairvoyant(&self, status: &[GapStatus], p: Pos) -> f64 {
        let mut best = self.t.detour[p];
        for (g, st) in status.iter().enumerate() {
            if *st != GapStatus::Impassable {
                best = best.min(self.through(p, g));
            }
        }
        best
    }

    /// The children of observing gap `g` from viewpoint `v` in state `s`.
    pub fn children(&self, s: &State, v: usize, g: usize) -> Vec<Child> {
        let t = self.t;
        let n_g = t.n_g();
        let newly = t.resolve_mask(v, g, self.unresolved_mask(s));
        let [fa, fb] = t.gap_features[g];
        let mut out = Vec::new();
        for_each_combo(t, newly, |wc, assign| {
            let mut base = s.clone();
            base.pos = v as u32;
            base.look = g as u8;
            base.obs_left = s.obs_left.saturating_sub(1);
            for &(fi, h) in assign {
                base.resolved[fi] = h as u8;
            }
            let ha = self.hyp_of(&base, fa).unwrap_or(0);
            let hb = self.hyp_of(&base, fb).unwrap_or(0);
            let hyps: Vec<(usize, usize)> = assign.to_vec();
            let k = hyp_index(n_g, v, g, ha, hb);
            // The child in which gap `g` is known as `know`.
            let child = |prob: f64, know: GapKnow, kind: OutcomeKind, hypotheses| {
                let mut state = base.clone();
                state.gaps[g] = know;
                Child {
                    prob,
                    hypotheses,
                    outcome: kind,
                    state,
                }
            };
            let (prior, o) = match s.gaps[g] {
                GapKnow::Measured(m, var) => {
                    let w = Width {
                        mean: f64::from_bits(m),
                        var: f64::from_bits(var),
                    };
                    (w, self.outcome_of(&w, t.obs_var[k]))
                }
                _ => {
                    let w = t.prior[g][ha * MAX_HYPOTHESES + hb];
                    if let Some(pass) = t.decided(&w) {
                        let know = if pass {
                            GapKnow::Passable
                        } else {
                            GapKnow::Impassable
                        };
                        out.push(child(wc, know, OutcomeKind::Settled(pass), hyps));
                        return;
                    }
                    (w, t.first[k])
                }
            };
            for (p, know, kind) in [
                (o.passable, GapKnow::Passable, OutcomeKind::Passable),
                (o.impassable, GapKnow::Impassable, OutcomeKind::Impassable),
            ] {
                if p > 0.0 {
                    out.push(child(wc * p, know, kind, hyps.clone()));
                }
            }
            if o.undecided > 1e-12 {
                let n = self.cfg.undecided_nodes.max(1);
                let means = undecided_nodes(
                    prior.mean,
                    o.mean_sigma,
                    o.band_low,
                    o.band_high,
                    n,
                    t.robot_width,
                    o.posterior_sigma,
                );
                let var1 = o.posterior_sigma * o.posterior_sigma;
                for (kk, m) in means.into_iter().enumerate() {
                    let know = GapKnow::Measured(m.to_bits(), var1.to_bits());
                    let kind = OutcomeKind::Undecided { k: kk, n, mean: m };
                    out.push(child(wc * o.undecided / n as f64, know, kind, hyps.clone()));
                }
            }
        });
        self.unknown_children(s, v, g, &mut out);
        out
    }

    /// The "none of these" branches of observing gap `g` from `v`
    /// (model.md §6.10): with the target's open features `O`
    /// ([`Self::open_none`]), every child of `out` is scaled by
    /// `Π_O (1 − p_f)` and settles them; for every nonempty `N ⊆ O` one more
    /// child, probability `Π_N p_f Π_{O∖N} (1 − p_f)`, in which every gap
    /// bounded by a feature of `N` is impassable (nothing else learnt).
    fn unknown_children(&self, s: &State, v: usize, g: usize, out: &mut Vec<Child>) {
        let open = self.open_none(s, g);
        if open == 0 {
            return;
        }
        let t = self.t;
        let feats: Vec<usize> = t.gap_features[g]
            .into_iter()
            .filter(|&f| open & (1 << f) != 0)
            .collect();
        let known: f64 = feats.iter().map(|&f| 1.0 - t.p_none[f]).product();
        for c in out.iter_mut() {
            c.prob *= known;
            c.state.settled_none |= open;
        }
        for subset in 1u32..(1 << feats.len()) {
            let mut prob = 1.0;
            let mut none = 0u32;
            for (k, &f) in feats.iter().enumerate() {
                if subset & (1 << k) != 0 {
                    prob *= t.p_none[f];
                    none |= 1 << f;
                } else {
                    prob *= 1.0 - t.p_none[f];
                }
            }
            if prob <= 0.0 {
                continue;
            }
            let mut state = s.clone();
            state.pos = v as u32;
            state.look = g as u8;
            state.obs_left = s.obs_left.saturating_sub(1);
            state.settled_none |= open;
            for (gi, fs) in t.gap_features.iter().enumerate() {
                if fs.iter().any(|&f| none & (1 << f) != 0) {
                    state.gaps[gi] = GapKnow::Impassable;
                }
            }
            out.push(Child {
                prob,
                hypotheses: Vec::new(),
                outcome: OutcomeKind::Unknown,
                state,
            });
        }
    }
}
