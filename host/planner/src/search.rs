//! The AND/OR search: the recurrence of SPEC §6 with branch and bound.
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

use std::collections::HashMap;
use std::time::Instant;

use super::model::{hyp_index, Pos, Tables, MAX_FEATURES, MAX_GAPS, MAX_HYPOTHESES};
use crate::width::{normal_cdf, outcome, Outcome, Width};

/// A small multiplicative hasher (the rustc "Fx" hash) for the memo: the
/// keys are planner states, not adversarial input.
#[derive(Clone, Copy, Default)]
pub struct FxHasher(u64);

impl FxHasher {
    #[inline]
    fn add(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

impl std::hash::Hasher for FxHasher {
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        let mut chunks = bytes.chunks_exact(8);
        for c in &mut chunks {
            let mut b = [0u8; 8];
            b.copy_from_slice(c);
            self.add(u64::from_le_bytes(b));
        }
        for &b in chunks.remainder() {
            self.add(b as u64);
        }
    }
    #[inline]
    fn write_u8(&mut self, i: u8) {
        self.add(i as u64);
    }
    #[inline]
    fn write_u32(&mut self, i: u32) {
        self.add(i as u64);
    }
    #[inline]
    fn write_u64(&mut self, i: u64) {
        self.add(i);
    }
    #[inline]
    fn write_usize(&mut self, i: usize) {
        self.add(i as u64);
    }
    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }
}

/// Builds [`FxHasher`]s.
pub type FxBuild = std::hash::BuildHasherDefault<FxHasher>;

/// "Not resolved yet" in [`State::resolved`].
pub const UNRESOLVED: u8 = u8::MAX;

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

/// `Φ(3)`: the posterior passability probability at the 3σ decision line.
pub const PHI3: f64 = 0.998_650_101_968_369_9;

/// Perfect-sensor passability bound `min(1, P(w > W) / Φ(3))` of a width
/// `N(mean, var)` for robot width `robot` (m).
pub fn pass_cap(mean: f64, var: f64, robot: f64) -> f64 {
    let sd = var.max(0.0).sqrt();
    let p = if sd > 0.0 {
        normal_cdf((mean - robot) / sd)
    } else if mean > robot {
        1.0
    } else {
        0.0
    };
    (p / PHI3).min(1.0)
}

/// Bound programs of one joint hypothesis of a target's features.
#[derive(Clone, Debug)]
struct TargetCombo {
    weight: f64,
    ha: usize,
    hb: usize,
    settled: Option<bool>,
    measured: Option<Width>,
    p_star: f64,
    pass: Vec<World>,
    imp: Vec<World>,
    und: Vec<World>,
    /// Whether the target is still worth observing in some world of `und`
    /// (otherwise the undecided slices' caps do not enter the bound).
    caps_matter: bool,
    /// When the child has exactly one observation left: the smallest
    /// predicted variance (m²) of any viewpoint for the target under
    /// `(ha, hb)` (eq. 5's `P_passable` at it caps the slices further).
    best_var: Option<f64>,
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
    /// SPEC §5 disambiguation checks run (each memoised per viewpoint,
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
    memo: HashMap<State, Memo, FxBuild>,
    slice_cache: std::cell::RefCell<HashMap<usize, Vec<f64>, FxBuild>>,
    caps_buf: std::cell::RefCell<Vec<f64>>,
    /// The last exact slice caps of a measured target: key (posterior mean
    /// and variance bits, table index, slices).
    #[allow(clippy::type_complexity)]
    last_caps: std::cell::RefCell<Option<((u64, u64, usize, usize), Vec<f64>)>>,
    /// Counters.
    pub stats: Stats,
    /// Set when the deadline passed: results are feasible, not proven optimal.
    pub timed_out: bool,
    max_obs: usize,
    ticks: u32,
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

/// Inverse of the standard normal CDF (Acklam's rational approximation
/// refined by one Halley step; relative error below 1e-13 in the body).
pub fn normal_quantile(p: f64) -> f64 {
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let pl = 0.02425;
    let x = if p < pl {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - pl {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    // One Halley step.
    let e = normal_cdf(x) - p;
    let u = e * (2.0 * core::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

fn normal_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * core::f64::consts::PI).sqrt()
}

/// The undecided branch of eq. 5, discretised: the posterior mean
/// `w₁ ~ N(w₀, σ_w1²)` restricted to the band `[lo, hi] = [W − 3σ₁, W + 3σ₁]`
/// is cut into `n` slices of equal probability (each carries
/// `P_undecided / n`). Each slice is represented by the mean `m_k` whose
/// perfect-sensor passability `Φ((m_k − W)/σ₁)` equals the slice average
/// of `Φ((w₁ − W)/σ₁)` (8-point Gauss–Legendre per slice): the discretised
/// tree keeps the martingale property the lower bound relies on (see
/// `docs/planner.md`). Returns the slice means (m).
pub fn undecided_nodes(
    w0: f64,
    sw: f64,
    lo: f64,
    hi: f64,
    n: usize,
    robot: f64,
    s1: f64,
) -> Vec<f64> {
    let n = n.max(1);
    if sw <= 0.0 || s1 <= 0.0 {
        return vec![w0.clamp(lo, hi); n];
    }
    let a = (lo - w0) / sw;
    let b = (hi - w0) / sw;
    let pa = normal_cdf(a);
    let pb = normal_cdf(b);
    let mut cuts = Vec::with_capacity(n + 1);
    cuts.push(a);
    for j in 1..n {
        cuts.push(normal_quantile(pa + (pb - pa) * j as f64 / n as f64).clamp(a, b));
    }
    cuts.push(b);
    const GX: [f64; 4] = [
        0.183_434_642_495_649_8,
        0.525_532_409_916_329,
        0.796_666_477_413_626_7,
        0.960_289_856_497_536_3,
    ];
    const GW: [f64; 4] = [
        0.362_683_783_378_362,
        0.313_706_645_877_887_3,
        0.222_381_034_453_374_5,
        0.101_228_536_290_376_3,
    ];
    (0..n)
        .map(|j| {
            let (x, y) = (cuts[j], cuts[j + 1]);
            let (c, h) = ((x + y) / 2.0, (y - x) / 2.0);
            let (mut num, mut den) = (0.0, 0.0);
            for k in 0..4 {
                for sgn in [-1.0, 1.0] {
                    let z = c + sgn * h * GX[k];
                    let wz = GW[k] * normal_pdf(z);
                    den += wz;
                    num += wz * normal_cdf((w0 + sw * z - robot) / s1);
                }
            }
            let m = if den > 1e-300 {
                let avg = (num / den).clamp(1e-300, 1.0 - 1e-16);
                robot + s1 * normal_quantile(avg)
            } else {
                w0 + sw * c
            };
            m.clamp(lo, hi)
        })
        .collect()
}

/// Upper bounds of the passability caps `min(1, P*/Φ(3))` of the slices
/// of [`undecided_nodes`] (same arguments), written to `out`: each slice's
/// representative mean lies inside its slice (its perfect-sensor
/// passability is the slice average of an increasing function), so the cap
/// at the slice's upper end bounds its cap. Costs `n − 1` quantiles
/// instead of the slice quadratures; a `1e-12` margin covers rounding.
#[allow(clippy::too_many_arguments)]
pub fn upper_slice_caps(
    w0: f64,
    sw: f64,
    lo: f64,
    hi: f64,
    n: usize,
    robot: f64,
    s1: f64,
    best_var: Option<f64>,
    out: &mut Vec<f64>,
) {
    let n = n.max(1);
    out.clear();
    if sw <= 0.0 || s1 <= 0.0 {
        out.resize(n, 1.0);
        return;
    }
    let a = (lo - w0) / sw;
    let b = (hi - w0) / sw;
    let (pa, pb) = (normal_cdf(a), normal_cdf(b));
    let var1 = s1 * s1;
    for j in 1..=n {
        let z = if j < n {
            normal_quantile(pa + (pb - pa) * j as f64 / n as f64).clamp(a, b)
        } else {
            b
        };
        let w = w0 + sw * z;
        let q = if j < n { pass_cap(w, var1, robot) } else { 1.0 };
        out.push((last_cap(q, w, var1, robot, best_var) + 1e-12).min(1.0));
    }
}

/// A slice's cap `q` for a width `N(m, var)` (m, m²), tightened when only
/// one observation is left: the gap can then only end known passable
/// through that observation, with probability at most eq. 5's
/// `P_passable` at the smallest predicted variance `best_var` of any
/// viewpoint (it falls as the variance grows, and rises with `m`).
fn last_cap(q: f64, m: f64, var: f64, robot: f64, best_var: Option<f64>) -> f64 {
    match best_var {
        Some(bv) => q.min(outcome(&Width { mean: m, var }, bv, robot).passable),
        None => q,
    }
}

impl<'a> Search<'a> {
    /// A search over `t` allowing `max_obs` observations.
    pub fn new(t: &'a Tables<'a>, cfg: SearchConfig, max_obs: usize) -> Self {
        let d = max_obs.max(1);
        Self {
            t,
            cfg,
            memo: HashMap::default(),
            slice_cache: std::cell::RefCell::new(HashMap::default()),
            caps_buf: std::cell::RefCell::new(Vec::new()),
            last_caps: std::cell::RefCell::new(None),
            stats: Stats {
                candidates_by_depth: vec![0; d],
                pruned_by_depth: vec![0; d],
                pruned_fraction_by_depth: vec![0.0; d],
                ..Stats::default()
            },
            timed_out: false,
            max_obs,
            ticks: 0,
        }
    }

    /// The root state at the start.
    pub fn root(&self) -> State {
        State {
            pos: self.t.n_v as u32,
            obs_left: self.max_obs.min(u8::MAX as usize) as u8,
            resolved: [UNRESOLVED; MAX_FEATURES],
            gaps: [GapKnow::Unmeasured; MAX_GAPS],
        }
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

    /// Status of gap `g` in `s` (known passable only when passable under
    /// every remaining hypothesis of its features).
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
                if all_pass {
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

    /// The worlds of state `s` for the lower bound: one per joint
    /// hypothesis of the unresolved features bounding unmeasured gaps, with
    /// its weight, the gaps passable in it (cost: the drive) and the gaps
    /// still undecided in it (cost: one more observation, then the drive;
    /// only while observations are left).
    pub fn worlds(&self, s: &State) -> Vec<World> {
        let t = self.t;
        let n_g = t.n_g();
        let mut mask = 0u32;
        for g in 0..n_g {
            if s.gaps[g] == GapKnow::Unmeasured {
                let [fa, fb] = t.gap_features[g];
                for f in [fa, fb] {
                    if self.hyp_of(s, f).is_none() {
                        mask |= 1 << f;
                    }
                }
            }
        }
        let can_observe = s.obs_left > 0;
        let last = s.obs_left == 1;
        let mut known = [false; MAX_GAPS];
        for (g, k) in known.iter_mut().enumerate().take(n_g) {
            *k = self.gap_status(s, g) == GapStatus::Passable;
        }
        let mut out = Vec::new();
        for_each_combo(t, mask, |w, assign| {
            let hyp = |f: usize| -> usize {
                assign
                    .iter()
                    .find(|(fi, _)| *fi == f)
                    .map(|(_, h)| *h)
                    .or_else(|| self.hyp_of(s, f))
                    .unwrap_or(0)
            };
            let (mut direct, mut plus_t) = (0u8, 0u8);
            let mut q = [0.0; MAX_GAPS];
            for g in 0..n_g {
                let [fa, fb] = t.gap_features[g];
                let (st, width) = match s.gaps[g] {
                    GapKnow::Passable => (Some(true), None),
                    GapKnow::Impassable => (Some(false), None),
                    GapKnow::Measured(m, v) => (None, Some((f64::from_bits(m), f64::from_bits(v)))),
                    GapKnow::Unmeasured => {
                        let w = t.prior[g][hyp(fa) * MAX_HYPOTHESES + hyp(fb)];
                        (t.decided(&w), Some((w.mean, w.var)))
                    }
                };
                match st {
                    Some(true) if known[g] => direct |= 1 << g,
                    Some(true) => {
                        // Passable in this world, but the hypotheses must
                        // first be resolved by an observation.
                        if can_observe {
                            plus_t |= 1 << g;
                            q[g] = 1.0;
                        }
                    }
                    Some(false) => {}
                    None => {
                        if can_observe {
                            plus_t |= 1 << g;
                            let (m, v) = width.unwrap_or((0.0, 0.0));
                            q[g] = pass_cap(m, v, t.robot_width);
                            if last {
                                // One observation left: the gap ends known
                                // passable only if that one observation
                                // says so, with probability at most eq. 5's
                                // P_passable at the smallest predicted
                                // variance of any viewpoint (it falls as
                                // the variance grows).
                                let i = (g * MAX_HYPOTHESES + hyp(fa)) * MAX_HYPOTHESES + hyp(fb);
                                let var = t.min_obs_var[i];
                                if var.is_finite() {
                                    let w = Width { mean: m, var: v };
                                    q[g] = q[g].min(outcome(&w, var, t.robot_width).passable);
                                }
                            }
                        }
                    }
                }
            }
            out.push(World {
                weight: w,
                direct,
                plus_t,
                q,
            });
        });
        out
    }

    /// Expected lower bound (s) of a set of worlds at position `p`; with
    /// `over = Some((g, q))` gap `g`'s passability cap is replaced by `q`.
    #[inline]
    pub fn eval_worlds_with(&self, worlds: &[World], p: Pos, over: Option<(usize, f64)>) -> f64 {
        let t = self.t;
        let n_g = t.n_g();
        self.eval_worlds_costs(
            worlds,
            t.detour[p],
            &t.through[p * n_g..(p + 1) * n_g],
            over,
        )
    }

    /// [`Self::eval_worlds_with`] on explicit terminal costs (s): the detour
    /// `det` and the drive through each gap `thr`. Nondecreasing in every
    /// cost, so lower bounds of the costs give a lower bound.
    pub fn eval_worlds_costs(
        &self,
        worlds: &[World],
        det: f64,
        thr: &[f64],
        over: Option<(usize, f64)>,
    ) -> f64 {
        let t = self.t;
        let mut total = 0.0;
        for w in worlds {
            let mut direct = det;
            for (g, c) in thr.iter().enumerate() {
                if w.direct & (1 << g) != 0 {
                    direct = direct.min(*c);
                }
            }
            if w.plus_t == 0 {
                total += w.weight * direct;
                continue;
            }
            // Undecided gaps cheaper than the direct option, cheapest first:
            // each is driven through with probability at most its cap.
            let mut und: [(f64, f64); MAX_GAPS] = [(0.0, 0.0); MAX_GAPS];
            let mut nu = 0;
            for (g, c) in thr.iter().enumerate() {
                if w.plus_t & (1 << g) != 0 && *c < direct {
                    let q = match over {
                        Some((og, oq)) if og == g => oq,
                        _ => w.q[g],
                    };
                    if q > 0.0 {
                        und[nu] = (*c, q);
                        nu += 1;
                    }
                }
            }
            let und = &mut und[..nu];
            und.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut rem = 1.0;
            let mut acc = 0.0;
            for &(c, q) in und.iter() {
                let take = q.min(rem);
                acc += take * c;
                rem -= take;
                if rem <= 0.0 {
                    break;
                }
            }
            acc += rem.max(0.0) * direct;
            total += w.weight * direct.min(t.t_obs + acc);
        }
        total
    }

    /// Expected lower bound (s) of a set of worlds at position `p`.
    #[inline]
    pub fn eval_worlds(&self, worlds: &[World], p: Pos) -> f64 {
        self.eval_worlds_with(worlds, p, None)
    }

    /// Like [`Self::state_bound`] with undecided gaps free of the extra
    /// observation: every candidate observation at `s` costs at least the
    /// observation time plus this (triangle inequality).
    fn relaxed_bound(&self, s: &State, p: Pos) -> f64 {
        self.relaxed_worlds(&self.worlds(s), p)
    }

    /// [`Self::relaxed_bound`] on prebuilt worlds.
    fn relaxed_worlds(&self, worlds: &[World], p: Pos) -> f64 {
        let t = self.t;
        let n_g = t.n_g();
        let det = t.detour[p];
        let thr = &t.through[p * n_g..(p + 1) * n_g];
        worlds
            .iter()
            .map(|w| {
                let mut best = det;
                for (g, c) in thr.iter().enumerate() {
                    if (w.direct | w.plus_t) & (1 << g) != 0 {
                        best = best.min(*c);
                    }
                }
                w.weight * best
            })
            .sum()
    }

    /// Lower bound (s) of the optimal cost from state `s` at position `p`:
    /// the expectation over the joint hypotheses of the unresolved features
    /// of the cost with perfect sensor information — in each world, a gap
    /// already known passable (or passable by the hypotheses alone) costs
    /// the drive, an undecided one at least one more observation and the
    /// drive, the detour its drive. See `docs/planner.md` for why this is
    /// admissible.
    pub fn state_bound(&self, s: &State, p: Pos) -> f64 {
        self.eval_worlds(&self.worlds(s), p)
    }

    /// The bound programs of observing gap `g` from state `s` (independent
    /// of the viewpoint): per joint hypothesis of `g`'s unresolved features.
    fn target_programs(&self, s: &State, g: usize, newly: u32) -> Vec<TargetCombo> {
        let t = self.t;
        let [fa, fb] = t.gap_features[g];
        let mut mask = newly & self.unresolved_mask(s);
        for f in [fa, fb] {
            if self.hyp_of(s, f).is_none() {
                mask |= 1 << f;
            }
        }
        let mut out = Vec::new();
        for_each_combo(t, mask, |w, assign| {
            let mut base = s.clone();
            base.obs_left = s.obs_left.saturating_sub(1);
            for &(fi, h) in assign {
                base.resolved[fi] = h as u8;
            }
            let ha = self.hyp_of(&base, fa).unwrap_or(0);
            let hb = self.hyp_of(&base, fb).unwrap_or(0);
            let measured = match s.gaps[g] {
                GapKnow::Measured(m, var) => Some(Width {
                    mean: f64::from_bits(m),
                    var: f64::from_bits(var),
                }),
                _ => None,
            };
            let prior = measured.unwrap_or(t.prior[g][ha * MAX_HYPOTHESES + hb]);
            let settled = if measured.is_none() {
                t.decided(&prior)
            } else {
                None
            };
            let with = |k: GapKnow| {
                let mut st = base.clone();
                st.gaps[g] = k;
                self.worlds(&st)
            };
            let pass = with(GapKnow::Passable);
            let imp = with(GapKnow::Impassable);
            let und = with(GapKnow::Measured(0, 0));
            let sd = prior.var.max(0.0).sqrt();
            let p_star = if sd > 0.0 {
                1.0 - normal_cdf((t.robot_width - prior.mean) / sd)
            } else if prior.mean > t.robot_width {
                1.0
            } else {
                0.0
            };
            let caps_matter = und.iter().any(|w| w.plus_t & (1 << g) != 0);
            let best_var = Some(t.min_obs_var[(g * MAX_HYPOTHESES + ha) * MAX_HYPOTHESES + hb])
                .filter(|v| base.obs_left == 1 && v.is_finite());
            out.push(TargetCombo {
                weight: w,
                ha,
                hb,
                settled,
                measured,
                p_star,
                pass,
                imp,
                und,
                caps_matter,
                best_var,
            });
        });
        // Combos sharing the target's hypotheses share its eq. 5 outcome.
        out.sort_by_key(|c| (c.ha, c.hb));
        out
    }

    /// Passability caps of the undecided slices of an observation, written
    /// to `out` (cached for first observations, index `k` of the
    /// per-hypothesis tables). With `exact` false, only upper bounds of
    /// the caps: each slice's representative mean lies inside its slice
    /// (it is the mean whose perfect-sensor passability is the slice
    /// average, and that passability is increasing in the width), so the
    /// cap at the slice's upper end bounds its cap; costs `n − 1`
    /// quantiles instead of the slice quadratures. The bound is
    /// nonincreasing in every cap, so upper caps give a lower bound.
    fn slice_caps(
        &self,
        measured: Option<Width>,
        k: usize,
        o: &Outcome,
        c: &TargetCombo,
        exact: bool,
        out: &mut Vec<f64>,
    ) {
        let t = self.t;
        let n = self.cfg.undecided_nodes.max(1);
        out.clear();
        let ck = 2 * k + c.best_var.is_some() as usize;
        if measured.is_none() {
            if let Some(q) = self.slice_cache.borrow().get(&ck) {
                out.extend_from_slice(q);
                return;
            }
        }
        let w0 = measured
            .map(|w| w.mean)
            .unwrap_or(t.prior_of(c.ha, c.hb, k).mean);
        let var1 = o.posterior_sigma * o.posterior_sigma;
        let (sw, s1) = (o.mean_sigma, o.posterior_sigma);
        let memo_key = measured.map(|w| (w.mean.to_bits(), w.var.to_bits(), ck, n));
        if exact {
            if let (Some(key), Some((last, q))) = (memo_key, &*self.last_caps.borrow()) {
                if key == *last {
                    out.extend_from_slice(q);
                    return;
                }
            }
        }
        if !exact && measured.is_some() {
            upper_slice_caps(
                w0,
                sw,
                o.band_low,
                o.band_high,
                n,
                t.robot_width,
                s1,
                c.best_var,
                out,
            );
            return;
        }
        out.extend(
            undecided_nodes(w0, sw, o.band_low, o.band_high, n, t.robot_width, s1)
                .into_iter()
                .map(|m| {
                    last_cap(
                        pass_cap(m, var1, t.robot_width),
                        m,
                        var1,
                        t.robot_width,
                        c.best_var,
                    )
                }),
        );
        match memo_key {
            None => {
                self.slice_cache.borrow_mut().insert(ck, out.clone());
            }
            Some(key) => {
                let mut last = self.last_caps.borrow_mut();
                match &mut *last {
                    Some((l, q)) => {
                        *l = key;
                        q.clear();
                        q.extend_from_slice(out);
                    }
                    None => *last = Some((key, out.clone())),
                }
            }
        }
    }

    /// Lower bound of the expected cost after observing target `g`, for any
    /// viewpoint whose terminal costs are at least `det` and `thr`, any
    /// observation variance: the perfect-sensor probability caps the
    /// passable branch (passable ≤ undecided with cap 1 ≤ impassable).
    fn cell_bound(
        &self,
        progs: &[TargetCombo],
        g: usize,
        cell: &super::model::Cell,
        det: f64,
        thr: &[f64],
    ) -> f64 {
        let t = self.t;
        let mut e = 0.0;
        let mut key = (usize::MAX, usize::MAX);
        let mut cap = 1.0;
        for c in progs {
            let x = match c.settled {
                Some(true) => self.eval_worlds_costs(&c.pass, det, thr, None),
                Some(false) => self.eval_worlds_costs(&c.imp, det, thr, None),
                None => {
                    // P_passable falls as the observation variance grows, so
                    // the cell's smallest variance caps it (and so does p*).
                    // Programs are sorted by (ha, hb): one cap per pair.
                    if key != (c.ha, c.hb) {
                        key = (c.ha, c.hb);
                        let i = (g * MAX_HYPOTHESES + c.ha) * MAX_HYPOTHESES + c.hb;
                        let var = cell.min_var[i];
                        cap = match c.measured {
                            _ if !var.is_finite() => c.p_star,
                            None => cell.min_var_pass[i].min(c.p_star),
                            Some(w) => outcome(&w, var, t.robot_width).passable.min(c.p_star),
                        };
                    }
                    cap * self.eval_worlds_costs(&c.pass, det, thr, None)
                        + (1.0 - cap) * self.eval_worlds_costs(&c.und, det, thr, Some((g, 1.0)))
                }
            };
            e += c.weight * x;
        }
        e
    }

    /// Candidate bound from prebuilt programs; `None` when a cheaper bound
    /// (perfect-sensor pre-check, then upper slice caps) already reaches
    /// `cutoff`.
    fn bound_from_programs(
        &self,
        progs: &[TargetCombo],
        p: Pos,
        v: usize,
        g: usize,
        cutoff: f64,
    ) -> Option<f64> {
        let t = self.t;
        let base = t.motion(p, v) + t.t_obs;
        if progs.iter().any(|c| c.measured.is_some()) {
            // Perfect sensor pre-check: P_passable ≤ P(w > W) = p* for an
            // undecided width, and the passable bound ≤ the undecided bound
            // with the cap at 1 ≤ the impassable bound.
            let mut c1 = base;
            for c in progs {
                c1 += c.weight
                    * (c.p_star * self.eval_worlds(&c.pass, v)
                        + (1.0 - c.p_star) * self.eval_worlds_with(&c.und, v, Some((g, 1.0))));
            }
            if c1 >= cutoff {
                return None;
            }
            if progs.iter().any(|c| c.measured.is_some() && c.caps_matter)
                && base + self.programs_expectation(progs, v, g, false) >= cutoff
            {
                return None;
            }
        }
        Some(base + self.programs_expectation(progs, v, g, true))
    }

    /// Expectation over the AND node's edges of the children's state
    /// bounds, from prebuilt programs (sorted by `(ha, hb)`, so the eq. 5
    /// outcome and the slice caps are computed once per pair); `exact`
    /// as in [`Self::slice_caps`].
    fn programs_expectation(&self, progs: &[TargetCombo], v: usize, g: usize, exact: bool) -> f64 {
        let t = self.t;
        let n_g = t.n_g();
        let mut key = (usize::MAX, usize::MAX);
        let mut o = None;
        let mut caps = self.caps_buf.borrow_mut();
        let mut e = 0.0;
        for c in progs {
            let e_c = match c.settled {
                Some(true) => self.eval_worlds(&c.pass, v),
                Some(false) => self.eval_worlds(&c.imp, v),
                None => {
                    let k = hyp_index(n_g, v, g, c.ha, c.hb);
                    if key != (c.ha, c.hb) || o.is_none() {
                        key = (c.ha, c.hb);
                        let oc = match c.measured {
                            Some(w) => outcome(&w, t.obs_var[k], t.robot_width),
                            None => t.first[k],
                        };
                        caps.clear();
                        if oc.undecided > 1e-12 && c.caps_matter {
                            self.slice_caps(c.measured, k, &oc, c, exact, &mut caps);
                        }
                        o = Some(oc);
                    }
                    let Some(o) = o else { continue };
                    let mut x = 0.0;
                    if o.passable > 0.0 {
                        x += o.passable * self.eval_worlds(&c.pass, v);
                    }
                    if o.impassable > 0.0 {
                        x += o.impassable * self.eval_worlds(&c.imp, v);
                    }
                    if o.undecided > 1e-12 {
                        if c.caps_matter {
                            if caps.is_empty() {
                                // Computed for a combo of the same (ha, hb)
                                // whose caps did not matter.
                                self.slice_caps(c.measured, k, &o, c, exact, &mut caps);
                            }
                            let share = o.undecided / caps.len() as f64;
                            for &q in caps.iter() {
                                x += share * self.eval_worlds_with(&c.und, v, Some((g, q)));
                            }
                        } else {
                            x += o.undecided * self.eval_worlds(&c.und, v);
                        }
                    }
                    x
                }
            };
            e += c.weight * e_c;
        }
        e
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
            base.obs_left = s.obs_left.saturating_sub(1);
            for &(fi, h) in assign {
                base.resolved[fi] = h as u8;
            }
            let ha = self.hyp_of(&base, fa).unwrap_or(0);
            let hb = self.hyp_of(&base, fb).unwrap_or(0);
            let hyps: Vec<(usize, usize)> = assign.to_vec();
            let k = hyp_index(n_g, v, g, ha, hb);
            let (prior, o) = match s.gaps[g] {
                GapKnow::Measured(m, var) => {
                    let w = Width {
                        mean: f64::from_bits(m),
                        var: f64::from_bits(var),
                    };
                    (w, outcome(&w, t.obs_var[k], t.robot_width))
                }
                _ => {
                    let w = t.prior[g][ha * MAX_HYPOTHESES + hb];
                    if let Some(pass) = t.decided(&w) {
                        let mut st = base.clone();
                        st.gaps[g] = if pass {
                            GapKnow::Passable
                        } else {
                            GapKnow::Impassable
                        };
                        out.push(Child {
                            prob: wc,
                            hypotheses: hyps,
                            outcome: OutcomeKind::Settled(pass),
                            state: st,
                        });
                        return;
                    }
                    (w, t.first[k])
                }
            };
            if o.passable > 0.0 {
                let mut st = base.clone();
                st.gaps[g] = GapKnow::Passable;
                out.push(Child {
                    prob: wc * o.passable,
                    hypotheses: hyps.clone(),
                    outcome: OutcomeKind::Passable,
                    state: st,
                });
            }
            if o.impassable > 0.0 {
                let mut st = base.clone();
                st.gaps[g] = GapKnow::Impassable;
                out.push(Child {
                    prob: wc * o.impassable,
                    hypotheses: hyps.clone(),
                    outcome: OutcomeKind::Impassable,
                    state: st,
                });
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
                    let mut st = base.clone();
                    st.gaps[g] = GapKnow::Measured(m.to_bits(), var1.to_bits());
                    out.push(Child {
                        prob: wc * o.undecided / n as f64,
                        hypotheses: hyps.clone(),
                        outcome: OutcomeKind::Undecided { k: kk, n, mean: m },
                        state: st,
                    });
                }
            }
        });
        out
    }

    /// Lower bound (s) of observing gap `g` from `v` at state `s` from
    /// position `p`: motion + observation time + the expectation over
    /// the AND node's edges of [`Self::state_bound`] of each child. The
    /// undecided slices share one bound, so they are not enumerated.
    pub fn candidate_bound(&self, s: &State, p: Pos, v: usize, g: usize) -> f64 {
        let newly = self.t.resolve_mask(v, g, self.unresolved_mask(s));
        let progs = self.target_programs(s, g, newly);
        self.bound_from_programs(&progs, p, v, g, f64::INFINITY)
            .unwrap_or(f64::INFINITY)
    }

    fn depth(&self, s: &State) -> usize {
        self.max_obs.saturating_sub(s.obs_left as usize)
    }

    fn out_of_time(&mut self) -> bool {
        if self.timed_out {
            return true;
        }
        self.ticks = self.ticks.wrapping_add(1);
        if self.ticks % 64 == 0 {
            if let Some(d) = self.cfg.deadline {
                if Instant::now() >= d {
                    self.timed_out = true;
                }
            }
        }
        self.timed_out
    }

    /// Optimal cost (s) of the OR node `s`; exact when below `tau`,
    /// otherwise a lower bound that is `>= tau`.
    #[allow(clippy::needless_range_loop)]
    fn or_value(&mut self, s: &State, tau: f64) -> Val {
        if let Some(m) = self.memo.get(s) {
            match *m {
                Memo::Exact(v, _) => {
                    self.stats.memo_hits += 1;
                    return Val {
                        value: v,
                        exact: true,
                    };
                }
                Memo::AtLeast(b) if b >= tau => {
                    self.stats.memo_hits += 1;
                    return Val {
                        value: b,
                        exact: false,
                    };
                }
                Memo::AtLeast(_) => {}
            }
        }
        let t = self.t;
        let n_g = t.n_g();
        let p = s.pos as usize;
        let (mut best, mut choice) = self.best_terminal(s, p);
        let status: Vec<GapStatus> = (0..n_g).map(|g| self.gap_status(s, g)).collect();
        let any_undecided = status.contains(&GapStatus::Undecided);
        let exhaustive = self.cfg.exhaustive;
        // No observation can help: none left, nothing undecided, or even a
        // free ride to the cheapest conceivable terminal after one
        // observation is not cheaper than the incumbent.
        let no_choice = s.obs_left == 0 || !any_undecided;
        if no_choice || self.out_of_time() {
            self.memo.insert(s.clone(), Memo::Exact(best, choice));
            return Val {
                value: best,
                exact: true,
            };
        }
        if !exhaustive {
            // Every observation costs at least the observation time plus the
            // relaxed bound (which is at least the clairvoyant one).
            let lb_obs = t.t_obs + self.clairvoyant(&status, p).max(self.relaxed_bound(s, p));
            let cut = tau.min(best);
            if lb_obs >= cut {
                if best < tau {
                    self.memo.insert(s.clone(), Memo::Exact(best, choice));
                    return Val {
                        value: best,
                        exact: true,
                    };
                }
                let lb = best.min(lb_obs);
                self.memo.insert(s.clone(), Memo::AtLeast(lb));
                return Val {
                    value: lb,
                    exact: false,
                };
            }
        }
        self.stats.nodes_expanded += 1;
        let depth = self.depth(s).min(self.stats.candidates_by_depth.len() - 1);
        let unresolved = self.unresolved_mask(s);
        let cutoff0 = if exhaustive {
            f64::INFINITY
        } else {
            tau.min(best)
        };
        // Bound programs per (target, newly resolved features).
        let mut progs: HashMap<(usize, u32), Vec<TargetCombo>, FxBuild> = HashMap::default();
        let mut cands: Vec<(f64, usize, usize)> = Vec::new();
        let mut n_cand = 0u64;
        let mut n_pruned = 0u64;
        // Region pruning: a whole cell of the viewpoint grid is skipped when
        // a lower bound over the cell (distances to the cell's box, the
        // most optimistic resolution of hypotheses) reaches the cut-off.
        let mut members: Vec<usize> = Vec::with_capacity(t.n_v);
        if exhaustive {
            members.extend(0..t.n_v);
        } else {
            let mut cell_progs: Vec<Option<Vec<TargetCombo>>> = vec![None; n_g];
            for (ci, cell) in t.cells.iter().enumerate() {
                let count = |g: usize| -> u64 {
                    if status[g] != GapStatus::Undecided {
                        return 0;
                    }
                    let [fa, fb] = t.gap_features[g];
                    let need = ((unresolved >> fa) & 1) | (((unresolved >> fb) & 1) << 1);
                    t.cell_count(ci, g, need) as u64
                };
                let n_here: u64 = (0..n_g).map(count).sum();
                if n_here == 0 {
                    continue;
                }
                let (m_lb, det_lb, thr_lb) = t.cell_costs(cell, p);
                let mut lb = f64::INFINITY;
                for g in 0..n_g {
                    if count(g) == 0 {
                        continue;
                    }
                    let prog =
                        cell_progs[g].get_or_insert_with(|| self.target_programs(s, g, unresolved));
                    lb = lb.min(self.cell_bound(prog, g, cell, det_lb, &thr_lb));
                }
                if m_lb + t.t_obs + lb >= cutoff0 {
                    n_cand += n_here;
                    n_pruned += n_here;
                } else {
                    members.extend_from_slice(&cell.members);
                }
            }
        }
        // A candidate (viewpoint v, target gap g): the gap is undecided, the
        // viewpoint sees it, and it resolves the gap's unresolved features.
        let is_candidate = |v: usize, g: usize| {
            let [fa, fb] = t.gap_features[g];
            let need = unresolved & ((1 << fa) | (1 << fb));
            status[g] == GapStatus::Undecided && t.candidate(v, g, need)
        };
        // At the last observation the candidate bound is its exact value:
        // every child is a terminal state, whose state bound is its best
        // terminal action (no world can observe again, and the undecided
        // slices all end in the same terminal). Candidates are then
        // evaluated by their bound alone, and the cut-off tightens as the
        // best one improves.
        let last_level = !exhaustive && s.obs_left == 1;
        let state_worlds = if exhaustive {
            Vec::new()
        } else {
            self.worlds(s)
        };
        let mut cut = cutoff0;
        for &v in &members {
            let valid_here = (0..n_g).filter(|&g| is_candidate(v, g)).count() as u64;
            if valid_here == 0 {
                continue;
            }
            n_cand += valid_here;
            if !exhaustive {
                // Cheap bound first. Every observation from v costs at least the motion plus
                // the relaxed bound at v plus the observation time, and at
                // least the motion plus the state bound at v (observing
                // from v is one of the choices of the state at v).
                let c0 = t.motion(p, v)
                    + (t.t_obs + self.relaxed_worlds(&state_worlds, v))
                        .max(self.eval_worlds(&state_worlds, v));
                if c0 >= cut {
                    n_pruned += valid_here;
                    continue;
                }
            }
            for g in (0..n_g).filter(|&g| is_candidate(v, g)) {
                if exhaustive && !self.cfg.check_bounds {
                    cands.push((0.0, v, g));
                    continue;
                }
                self.stats.bounds_computed += 1;
                let newly = t.resolve_mask(v, g, unresolved);
                let prog = progs
                    .entry((g, newly))
                    .or_insert_with(|| self.target_programs(s, g, newly));
                match self.bound_from_programs(prog, p, v, g, cut) {
                    Some(b) if last_level && b < cut => {
                        best = b;
                        choice = Choice::Observe(v, g);
                        cut = tau.min(best);
                    }
                    Some(b) if exhaustive || b < cut => cands.push((b, v, g)),
                    _ => n_pruned += 1,
                }
            }
        }
        if !exhaustive {
            cands.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        let mut lb_rest = f64::INFINITY;
        for (idx, &(b, v, g)) in cands.iter().enumerate() {
            let cutoff = if exhaustive {
                f64::INFINITY
            } else {
                tau.min(best)
            };
            if b >= cutoff {
                n_pruned += (cands.len() - idx) as u64;
                lb_rest = lb_rest.min(b);
                break;
            }
            if self.timed_out {
                break;
            }
            let q = self.and_value(s, v, g, cutoff);
            if self.cfg.check_bounds && q.exact && b > q.value + 1e-9 * q.value.abs() {
                self.stats.bound_violations += 1;
            }
            if self.cfg.check_bounds && q.exact {
                self.stats.max_bound_excess = if self.stats.max_bound_excess == 0.0 {
                    b - q.value
                } else {
                    self.stats.max_bound_excess.max(b - q.value)
                };
            }
            if q.exact && q.value < best {
                best = q.value;
                choice = Choice::Observe(v, g);
            } else if !q.exact {
                lb_rest = lb_rest.min(q.value);
            }
        }
        self.stats.candidates_by_depth[depth] += n_cand;
        self.stats.pruned_by_depth[depth] += n_pruned;
        if best < tau || exhaustive || self.timed_out {
            self.memo.insert(s.clone(), Memo::Exact(best, choice));
            Val {
                value: best,
                exact: true,
            }
        } else {
            let lb = best.min(lb_rest).max(tau);
            self.memo.insert(s.clone(), Memo::AtLeast(lb));
            Val {
                value: lb,
                exact: false,
            }
        }
    }

    /// Expected cost (s) of observing gap `g` from `v` in `s`; exact when
    /// below `cutoff`, otherwise a lower bound `>= cutoff`.
    fn and_value(&mut self, s: &State, v: usize, g: usize, cutoff: f64) -> Val {
        self.stats.and_nodes += 1;
        let t = self.t;
        let p = s.pos as usize;
        let base = t.motion(p, v) + t.t_obs;
        if self.cfg.exhaustive {
            let kids = self.children(s, v, g);
            let mut sum = 0.0;
            for c in &kids {
                let r = self.or_value(&c.state, f64::INFINITY);
                sum += c.prob * r.value;
            }
            return Val {
                value: base + sum,
                exact: true,
            };
        }
        // Most probable children first: they tighten the sum fastest.
        let kids = self.children(s, v, g);
        let mut order: Vec<usize> = (0..kids.len()).collect();
        order.sort_by(|&a, &b| kids[b].prob.total_cmp(&kids[a].prob));
        let lbs: Vec<f64> = kids.iter().map(|c| self.state_bound(&c.state, v)).collect();
        let mut vals = vec![0.0; kids.len()];
        let mut partial = base + kids.iter().zip(&lbs).map(|(c, l)| c.prob * l).sum::<f64>();
        if partial >= cutoff {
            return Val {
                value: partial,
                exact: false,
            };
        }
        for &i in &order {
            let c = &kids[i];
            let rest = partial - c.prob * lbs[i];
            let child_tau = if c.prob > 0.0 {
                (cutoff - rest) / c.prob
            } else {
                f64::INFINITY
            };
            let r = self.or_value(&c.state, child_tau);
            partial = rest + c.prob * r.value.max(lbs[i]);
            if !r.exact {
                return Val {
                    value: partial.max(cutoff),
                    exact: false,
                };
            }
            vals[i] = r.value;
        }
        // All exact: sum in construction order so B&B and exhaustive agree
        // to rounding.
        let value = base + kids.iter().zip(&vals).map(|(c, v)| c.prob * v).sum::<f64>();
        if value >= cutoff {
            return Val {
                value,
                exact: false,
            };
        }
        Val { value, exact: true }
    }

    /// The stored choice and value of an OR node solved exactly.
    pub fn solved(&self, s: &State) -> Option<(f64, Choice)> {
        match self.memo.get(s) {
            Some(Memo::Exact(v, c)) => Some((*v, *c)),
            _ => None,
        }
    }

    /// Solve from the root; returns the optimal expected cost (s).
    pub fn solve(&mut self, root: &State) -> f64 {
        let r = self.or_value(root, f64::INFINITY);
        for d in 0..self.stats.candidates_by_depth.len() {
            let c = self.stats.candidates_by_depth[d];
            self.stats.pruned_fraction_by_depth[d] = if c > 0 {
                self.stats.pruned_by_depth[d] as f64 / c as f64
            } else {
                0.0
            };
        }
        r.value
    }

    /// The smallest lower bound over the valid targets of viewpoint `v` at
    /// state `s` (from its position), if any target is valid there.
    pub fn root_candidate_bound(&self, s: &State, v: usize) -> Option<f64> {
        let t = self.t;
        let n_g = t.n_g();
        let unresolved = self.unresolved_mask(s);
        let mut best: Option<f64> = None;
        for g in 0..n_g {
            let [fa, fb] = t.gap_features[g];
            let need = unresolved & ((1 << fa) | (1 << fb));
            if self.gap_status(s, g) != GapStatus::Undecided || !t.candidate(v, g, need) {
                continue;
            }
            let b = self.candidate_bound(s, s.pos as usize, v, g);
            best = Some(best.map_or(b, |x: f64| x.min(b)));
        }
        best
    }

    /// Exact values of every candidate at the root, with their bounds:
    /// `(viewpoint, gap, bound, exact)`. For verification; expensive.
    pub fn root_candidates_exact(&mut self, root: &State) -> Vec<(usize, usize, f64, f64)> {
        let t = self.t;
        let n_g = t.n_g();
        let p = root.pos as usize;
        let unresolved = self.unresolved_mask(root);
        let mut out = Vec::new();
        for v in 0..t.n_v {
            for g in 0..n_g {
                let [fa, fb] = t.gap_features[g];
                let need = unresolved & ((1 << fa) | (1 << fb));
                if self.gap_status(root, g) != GapStatus::Undecided || !t.candidate(v, g, need) {
                    continue;
                }
                let b = self.candidate_bound(root, p, v, g);
                let q = self.and_value(root, v, g, f64::INFINITY);
                out.push((v, g, b, q.value));
            }
        }
        out
    }
}
