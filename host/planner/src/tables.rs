//! What the planner precomputes once per problem ([`Tables`]): indices,
//! costs from every viewpoint, validity of every (viewpoint, target gap),
//! predicted observation variances, the eq. 5 outcomes of first
//! observations, and the viewpoint grid for region pruning.

use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicU32, AtomicU64, AtomicU8};

use nalgebra::Vector2;

use glance_model::gauss::Feature;
use glance_model::geometry::Pose;
use glance_model::width::{decided, distance, outcome, predicted_obs_var, Outcome, Width};

use crate::observability::Observability;
use crate::paths::Paths;
use crate::problem::{polyline_length, Detour, PlanningProblem};

/// Largest number of features a problem may have (bitmasks are `u32`).
pub const MAX_FEATURES: usize = 16;
/// Largest number of gaps a problem may have.
pub const MAX_GAPS: usize = 8;
/// Largest number of hypotheses per feature.
pub const MAX_HYPOTHESES: usize = 8;

/// A position in the search: a candidate viewpoint index or the start.
pub type Pos = usize;

/// What the planner precomputes once per problem: indices, costs from every
/// viewpoint, validity of every (viewpoint, target gap), predicted
/// observation variances and the eq. 5 outcomes of first observations.
///
/// The model.md §5 disambiguation check (the expensive part: a search along
/// four half-lines per ordered pair of hypotheses) is *not* precomputed: it
/// is evaluated on first use per (viewpoint, target gap, feature) and
/// memoised ([`Tables::resolves_feature`], [`Tables::resolve_mask`]), so
/// only the checks the search actually asks for are paid for.
pub struct Tables<'a> {
    /// Number of candidate viewpoints; position `n_v` is the start.
    pub n_v: usize,
    /// Positions (m): viewpoints then the start.
    pub pos: Vec<Vector2<f64>>,
    /// For each gap, the indices of its two features.
    pub gap_features: Vec<[usize; 2]>,
    /// Hypothesis count per feature.
    pub n_hyp: Vec<usize>,
    /// Hypothesis weights per feature.
    pub weights: Vec<Vec<f64>>,
    /// Per feature: the probability that its true position is none of its
    /// hypotheses (model.md §4.10, §6.10), in `[0, 1]`.
    pub p_none: Vec<f64>,
    /// `through[p * n_g + g]`: time (s) to go through gap `g` from position `p`.
    pub through: Vec<f64>,
    /// `detour[p]`: time (s) of the detour from position `p`.
    pub detour: Vec<f64>,
    /// Prior width of gap `g` under hypotheses `(ha, hb)`:
    /// `prior[g][ha * MAX_HYPOTHESES + hb]`.
    pub prior: Vec<Vec<Width>>,
    /// `valid[v * n_g + g]`: the rig at `v` looking at gap `g` sees both of
    /// its features (every hypothesis).
    pub valid: Vec<bool>,
    /// Memo of the model.md §5 check, `resolve_memo[(v * n_g + g) * n_f + f]`:
    /// 0 not computed yet, 1 feature `f` not resolved from `v` looking at
    /// `g`, 2 resolved (shared by the search's threads: a check two of
    /// them ask for at once is run twice, with the same answer).
    resolve_memo: Vec<AtomicU8>,
    /// Memo of the cell counts, `count_memo[(c * n_g + g) * 4 + need]`
    /// (`u32::MAX`: not computed yet); see [`Tables::cell_count`].
    count_memo: Vec<AtomicU32>,
    /// The observability model the memo is filled from.
    obs: &'a dyn Observability,
    /// The problem's features (world frame).
    features: &'a [Feature],
    /// model.md §5 checks run so far (statistics; with several threads a
    /// check two threads asked for at once may be counted twice).
    pub resolve_checks: AtomicU64,
    /// Heading (rad) of the rig at `v` looking at gap `g`.
    pub heading: Vec<f64>,
    /// Predicted width observation variance (m²) at `v` for gap `g` under
    /// `(ha, hb)`: `obs_var[(v * n_g + g) * H² + ha * H + hb]`, `H = MAX_HYPOTHESES`.
    pub obs_var: Vec<f64>,
    /// Eq. 5 outcome of the first observation, same index as `obs_var`.
    pub first: Vec<Outcome>,
    /// The viewpoint grid for region pruning.
    pub cells: Vec<Cell>,
    /// Smallest predicted width observation variance (m²) over all
    /// viewpoints per `(g, ha, hb)`: index `(g * H + ha) * H + hb`.
    pub min_obs_var: Vec<f64>,
    /// Per gap: first waypoint of the route and the route's length (m).
    pub gap_routes: Vec<(Vector2<f64>, f64)>,
    /// The detour: `Ok((first waypoint, length))` (m) or `Err(cost)` (s)
    /// from the start.
    pub detour_kind: Result<(Vector2<f64>, f64), f64>,
    /// Robot width (m).
    pub robot_width: f64,
    /// Collision-free path lengths and polylines.
    pub paths: Paths,
    /// Speed (m/s).
    pub speed: f64,
    /// Turn rate (rad/s).
    pub turn_rate: f64,
    /// Heading of the rig at the start (rad).
    pub start_heading: f64,
    /// Observation time (s).
    pub t_obs: f64,
}

/// A cell of the viewpoint grid used for region pruning.
#[derive(Clone, Debug)]
pub struct Cell {
    /// Lower-left corner of the members' bounding box (m).
    pub lo: Vector2<f64>,
    /// Upper-right corner (m).
    pub hi: Vector2<f64>,
    /// Viewpoint indices in the cell.
    pub members: Vec<usize>,
    /// Smallest predicted width observation variance (m²) over the members,
    /// per `(g, ha, hb)`: index `(g * H + ha) * H + hb`, `H = MAX_HYPOTHESES`.
    pub min_var: Vec<f64>,
    /// Eq. 5 `P_passable` of a first observation with that smallest
    /// variance (an upper bound over the members), same index.
    pub min_var_pass: Vec<f64>,
    /// Per gap: an arc `(centre, half width)` (rad) holding every member's
    /// heading towards the gap; a turn from `h` to any of them is at least
    /// `turn(h, centre) − half width`.
    pub heading_arc: Vec<(f64, f64)>,
    /// Lower bound (s) over the members of the detour's cost (straight
    /// distances from the cell's box).
    pub detour_lb: f64,
    /// Lower bound (s) over the members of the drive through each gap.
    pub through_lb: Vec<f64>,
}

fn box_distance(lo: &Vector2<f64>, hi: &Vector2<f64>, p: &Vector2<f64>) -> f64 {
    let dx = (lo.x - p.x).max(0.0).max(p.x - hi.x);
    let dy = (lo.y - p.y).max(0.0).max(p.y - hi.y);
    (dx * dx + dy * dy).sqrt()
}

/// Index into the per-(viewpoint, gap, ha, hb) tables.
pub fn hyp_index(n_g: usize, v: usize, g: usize, ha: usize, hb: usize) -> usize {
    ((v * n_g + g) * MAX_HYPOTHESES + ha) * MAX_HYPOTHESES + hb
}

impl<'a> Tables<'a> {
    /// Precompute everything for `problem` with the given observability
    /// model (the model.md §5 checks are left to first use).
    pub fn build(problem: &'a PlanningProblem, obs: &'a dyn Observability) -> Tables<'a> {
        Self::build_threads(problem, obs, 1)
    }

    /// [`Self::build`] on up to `threads` threads (the same tables).
    #[allow(clippy::needless_range_loop)]
    pub fn build_threads(
        problem: &'a PlanningProblem,
        obs: &'a dyn Observability,
        threads: usize,
    ) -> Tables<'a> {
        let n_v = problem.viewpoints.len();
        let n_g = problem.gaps.len();
        let mut pos = problem.viewpoints.clone();
        pos.push(problem.pose.position());
        let speed = problem.robot.speed;
        let gap_features: Vec<[usize; 2]> = problem
            .gaps
            .iter()
            .map(|g| {
                [
                    problem.feature_index(g.features[0]).unwrap_or(0),
                    problem.feature_index(g.features[1]).unwrap_or(0),
                ]
            })
            .collect();
        let n_hyp: Vec<usize> = problem
            .features
            .iter()
            .map(|f| f.hypotheses.len())
            .collect();
        let p_none: Vec<f64> = problem
            .features
            .iter()
            .map(|f| glance_model::fusion::sanitize_probability(f.p_none))
            .collect();
        let weights: Vec<Vec<f64>> = problem
            .features
            .iter()
            .map(|f| {
                // Renormalise so every joint weight sums to 1 exactly.
                let sum: f64 = f.hypotheses.iter().map(|h| h.weight).sum();
                f.hypotheses
                    .iter()
                    .map(|h| if sum > 0.0 { h.weight / sum } else { 0.0 })
                    .collect()
            })
            .collect();

        // Collision-free path lengths (crate::paths): a blocked gap costs
        // `∞` to go through, an unreachable viewpoint is no candidate.
        let paths = Paths::build(problem, &pos, threads);
        let mut through = Vec::with_capacity(pos.len() * n_g);
        let mut detour = Vec::with_capacity(pos.len());
        for p in 0..pos.len() {
            for (g, gap) in problem.gaps.iter().enumerate() {
                through.push((paths.approach[p * n_g + g] + polyline_length(&gap.route)) / speed);
            }
            detour.push(match &problem.detour {
                Detour::Route(_) => paths.detour[p] / speed,
                Detour::Cost(c) => c + paths.detour[p] / speed,
            });
        }

        let h2 = MAX_HYPOTHESES * MAX_HYPOTHESES;
        let mut prior = vec![
            vec![
                Width {
                    mean: 0.0,
                    var: 0.0
                };
                h2
            ];
            n_g
        ];
        for (g, [fa, fb]) in gap_features.iter().enumerate() {
            for (ha, a) in problem.features[*fa].hypotheses.iter().enumerate() {
                for (hb, b) in problem.features[*fb].hypotheses.iter().enumerate() {
                    let (mean, var) = distance(&a.position, &b.position);
                    prior[g][ha * MAX_HYPOTHESES + hb] = Width { mean, var };
                }
            }
        }

        // Per viewpoint (in parallel): heading, validity, predicted
        // variances and first outcomes towards every gap.
        let (zb, zt) = problem.segment;
        let no_outcome = Outcome {
            passable: 0.0,
            impassable: 0.0,
            undecided: 1.0,
            band_low: 0.0,
            band_high: 0.0,
            posterior_sigma: 0.0,
            mean_sigma: 0.0,
        };
        let mut valid = vec![false; n_v * n_g];
        let mut heading = vec![0.0; n_v * n_g];
        let mut obs_var = vec![f64::NAN; n_v * n_g * h2];
        let mut first = vec![no_outcome; n_v * n_g * h2];
        let row = |v: usize,
                   valid: &mut [bool],
                   heading: &mut [f64],
                   obs_var: &mut [f64],
                   first: &mut [Outcome]| {
            let vp = pos[v];
            for (g, [fa, fb]) in gap_features.iter().enumerate() {
                if !(paths.reachable[v] && paths.gap_clear[g]) {
                    continue;
                }
                let fa_ = &problem.features[*fa];
                let fb_ = &problem.features[*fb];
                // Look at the midpoint of the two mixtures' means.
                let mid = (mixture_mean(fa_) + mixture_mean(fb_)) / 2.0;
                let pose = Pose::looking_at(vp, mid);
                heading[g] = pose.theta;
                let sees_all = |f: &Feature| {
                    f.hypotheses
                        .iter()
                        .all(|h| obs.visible(&pose, &h.position.mean))
                };
                if !(sees_all(fa_) && sees_all(fb_)) {
                    continue;
                }
                let mut ok = true;
                for (ha, a) in fa_.hypotheses.iter().enumerate() {
                    for (hb, b) in fb_.hypotheses.iter().enumerate() {
                        let k = g * h2 + ha * MAX_HYPOTHESES + hb;
                        match predicted_obs_var(
                            &problem.rig,
                            &pose,
                            &a.position.mean,
                            &b.position.mean,
                            zb,
                            zt,
                        ) {
                            Some(var) if var.is_finite() => {
                                obs_var[k] = var;
                                first[k] = outcome(
                                    &prior[g][ha * MAX_HYPOTHESES + hb],
                                    var,
                                    problem.robot.width,
                                );
                            }
                            _ => ok = false,
                        }
                    }
                }
                valid[g] = ok;
            }
        };
        // Contiguous blocks of viewpoints, one per thread, written in place.
        let blocks = if n_v < crate::par::MIN_SHARED {
            1
        } else {
            threads.clamp(1, n_v)
        };
        let per = n_v.div_ceil(blocks).max(1);
        std::thread::scope(|sc| {
            if n_g == 0 {
                return;
            }
            let blocks = valid
                .chunks_mut(per * n_g)
                .zip(heading.chunks_mut(per * n_g))
                .zip(obs_var.chunks_mut(per * n_g * h2))
                .zip(first.chunks_mut(per * n_g * h2))
                .enumerate();
            let mut last = None;
            for (bi, (((va, he), ov), fi)) in blocks {
                let job = move || {
                    let n = va.len() / n_g;
                    for j in 0..n {
                        let (a, b) = (j * n_g, (j + 1) * n_g);
                        let (c, d) = (j * n_g * h2, (j + 1) * n_g * h2);
                        row(
                            bi * per + j,
                            &mut va[a..b],
                            &mut he[a..b],
                            &mut ov[c..d],
                            &mut fi[c..d],
                        );
                    }
                };
                // The last block on the calling thread.
                if let Some(prev) = last.replace(job) {
                    sc.spawn(prev);
                }
            }
            if let Some(mut job) = last {
                job();
            }
        });
        let gap_routes: Vec<(Vector2<f64>, f64)> = problem
            .gaps
            .iter()
            .enumerate()
            .map(|(gi, g)| {
                let len = if paths.gap_clear[gi] {
                    polyline_length(&g.route)
                } else {
                    f64::INFINITY
                };
                (g.route.first().copied().unwrap_or_default(), len)
            })
            .collect();
        let detour_kind = match &problem.detour {
            Detour::Route(r) => Ok((r.first().copied().unwrap_or_default(), paths.detour_legs)),
            Detour::Cost(c) => Err(*c),
        };
        // Viewpoint grid: about 25 viewpoints per cell.
        let mut cells = Vec::new();
        if n_v > 0 {
            let (mut lo, mut hi) = (pos[0], pos[0]);
            for p in &pos[..n_v] {
                lo = lo.inf(p);
                hi = hi.sup(p);
            }
            let area = ((hi.x - lo.x) * (hi.y - lo.y)).max(1e-6);
            let side = (area * 25.0 / n_v as f64).sqrt().max(1e-3);
            let nx = (((hi.x - lo.x) / side).floor() as usize + 1).min(1024);
            let ny = (((hi.y - lo.y) / side).floor() as usize + 1).min(1024);
            let mut grid: Vec<Vec<usize>> = vec![Vec::new(); nx * ny];
            for (v, p) in pos[..n_v].iter().enumerate() {
                let ix = (((p.x - lo.x) / side) as usize).min(nx - 1);
                let iy = (((p.y - lo.y) / side) as usize).min(ny - 1);
                grid[iy * nx + ix].push(v);
            }
            for members in grid.into_iter().filter(|m| !m.is_empty()) {
                let (mut clo, mut chi) = (pos[members[0]], pos[members[0]]);
                for &v in &members {
                    clo = clo.inf(&pos[v]);
                    chi = chi.sup(&pos[v]);
                }
                let h2 = MAX_HYPOTHESES * MAX_HYPOTHESES;
                let mut min_var = vec![f64::INFINITY; n_g * h2];
                for &v in &members {
                    for g in 0..n_g {
                        for k in 0..h2 {
                            let x = obs_var[(v * n_g + g) * h2 + k];
                            if x.is_finite() && x < min_var[g * h2 + k] {
                                min_var[g * h2 + k] = x;
                            }
                        }
                    }
                }
                let min_var_pass = (0..n_g * h2)
                    .map(|i| {
                        let var = min_var[i];
                        if var.is_finite() {
                            outcome(&prior[i / h2][i % h2], var, problem.robot.width).passable
                        } else {
                            1.0
                        }
                    })
                    .collect();
                // Per gap, an arc (centre, half width, rad) holding the
                // members' headings towards it.
                let heading_arc = (0..n_g)
                    .map(|g| {
                        let (sx, sy) = members.iter().fold((0.0, 0.0), |(x, y), &v| {
                            let h: f64 = heading[v * n_g + g];
                            (x + h.cos(), y + h.sin())
                        });
                        let c = sy.atan2(sx);
                        let half = members
                            .iter()
                            .map(|&v| crate::paths::turn(c, heading[v * n_g + g]))
                            .fold(0.0, f64::max);
                        (c, half)
                    })
                    .collect();
                let detour_lb = match detour_kind {
                    Ok((first, len)) => (box_distance(&clo, &chi, &first) + len) / speed,
                    Err(c) => c + box_distance(&clo, &chi, &pos[n_v]) / speed,
                };
                let through_lb = gap_routes
                    .iter()
                    .map(|(first, len)| (box_distance(&clo, &chi, first) + len) / speed)
                    .collect();
                cells.push(Cell {
                    lo: clo,
                    hi: chi,
                    members,
                    min_var,
                    min_var_pass,
                    heading_arc,
                    detour_lb,
                    through_lb,
                });
            }
        }
        let n_f = problem.features.len();
        let n_cells = cells.len();
        let mut min_obs_var = vec![f64::INFINITY; n_g * h2];
        for c in &cells {
            for (m, x) in min_obs_var.iter_mut().zip(&c.min_var) {
                *m = m.min(*x);
            }
        }
        Tables {
            resolve_memo: (0..n_v * n_g * n_f).map(|_| AtomicU8::new(0)).collect(),
            count_memo: (0..n_cells * n_g * 4)
                .map(|_| AtomicU32::new(u32::MAX))
                .collect(),
            obs,
            features: &problem.features,
            resolve_checks: AtomicU64::new(0),
            min_obs_var,
            cells,
            gap_routes,
            detour_kind,
            n_v,
            pos,
            gap_features,
            n_hyp,
            weights,
            p_none,
            through,
            detour,
            prior,
            valid,
            heading,
            obs_var,
            first,
            robot_width: problem.robot.width,
            paths,
            speed,
            turn_rate: problem.robot.turn_rate_deg.to_radians(),
            start_heading: problem.pose.theta,
            t_obs: problem.robot.observation_time,
        }
    }

    /// Whether an observation from viewpoint `v` looking at gap `g` resolves
    /// the ambiguity of feature `f` (model.md §5; false for an unambiguous
    /// feature or one not seen under every hypothesis). Memoised.
    pub fn resolves_feature(&self, v: usize, g: usize, f: usize) -> bool {
        let n_f = self.features.len();
        let i = (v * self.n_g() + g) * n_f + f;
        match self.resolve_memo[i].load(Relaxed) {
            1 => return false,
            2 => return true,
            _ => {}
        }
        let feature = &self.features[f];
        let pose = Pose::new(
            self.pos[v].x,
            self.pos[v].y,
            self.heading[v * self.n_g() + g],
        );
        let ok = feature.is_ambiguous()
            && feature
                .hypotheses
                .iter()
                .all(|h| self.obs.visible(&pose, &h.position.mean))
            && {
                self.resolve_checks.fetch_add(1, Relaxed);
                self.obs.resolves(&pose, feature)
            };
        self.resolve_memo[i].store(if ok { 2 } else { 1 }, Relaxed);
        ok
    }

    /// The features of `mask` (bit per feature) that an observation from
    /// `v` looking at gap `g` resolves (memoised model.md §5 checks).
    pub fn resolve_mask(&self, v: usize, g: usize, mask: u32) -> u32 {
        let mut out = 0;
        let mut m = mask;
        while m != 0 {
            let f = m.trailing_zeros() as usize;
            m &= m - 1;
            if f < self.features.len() && self.resolves_feature(v, g, f) {
                out |= 1 << f;
            }
        }
        out
    }

    /// Whether viewpoint `v` is a candidate for observing gap `g` when the
    /// features of `need` (a subset of the gap's two) must be resolved: it
    /// sees the gap and resolves every feature of `need`. Short-circuits.
    pub fn candidate(&self, v: usize, g: usize, need: u32) -> bool {
        if !self.valid[v * self.n_g() + g] {
            return false;
        }
        let mut m = need;
        while m != 0 {
            let f = m.trailing_zeros() as usize;
            m &= m - 1;
            if !self.resolves_feature(v, g, f) {
                return false;
            }
        }
        true
    }

    /// Number of members of cell `c` that are candidates for gap `g` when
    /// neither, the first, the second or both of its features must be
    /// resolved (`need = need_a | need_b << 1`). Memoised.
    pub fn cell_count(&self, c: usize, g: usize, need: u32) -> u32 {
        let i = (c * self.n_g() + g) * 4 + (need as usize & 3);
        let m = self.count_memo[i].load(Relaxed);
        if m != u32::MAX {
            return m;
        }
        let [fa, fb] = self.gap_features[g];
        let mut mask = 0u32;
        if need & 1 != 0 {
            mask |= 1 << fa;
        }
        if need & 2 != 0 {
            mask |= 1 << fb;
        }
        let n = self.cells[c]
            .members
            .iter()
            .filter(|&&v| self.candidate(v, g, mask))
            .count() as u32;
        self.count_memo[i].store(n, Relaxed);
        n
    }

    /// Prior width of the gap of per-hypothesis table index `k` under
    /// hypotheses `(ha, hb)`.
    pub fn prior_of(&self, ha: usize, hb: usize, k: usize) -> Width {
        let per_v = self.n_g() * MAX_HYPOTHESES * MAX_HYPOTHESES;
        let g = (k % per_v) / (MAX_HYPOTHESES * MAX_HYPOTHESES);
        self.prior[g][ha * MAX_HYPOTHESES + hb]
    }

    /// Lower bound over a cell of the motion time (s) from `p` (the
    /// straight distance to the cell's box); the cell's terminal costs'
    /// lower bounds are [`Cell::detour_lb`] and [`Cell::through_lb`].
    pub fn cell_motion(&self, cell: &Cell, p: Pos) -> f64 {
        box_distance(&cell.lo, &cell.hi, &self.pos[p]) / self.speed
    }

    /// Number of gaps.
    pub fn n_g(&self) -> usize {
        self.gap_features.len()
    }

    /// Motion time (s) between two positions: the shortest collision-free
    /// path's length over the speed ([`crate::paths`]).
    #[inline]
    pub fn motion(&self, a: Pos, b: Pos) -> f64 {
        self.paths.length(a, b) / self.speed
    }

    /// Motion time (s) of the move from position `a`, heading `from`
    /// (rad), to viewpoint `b`, arriving with heading `to`: the drive plus
    /// the turns on the spot at the start, at every bend of the path and
    /// at the end, at the turn rate ([`crate::paths::Paths::rotation`]).
    pub fn observe_motion(&self, a: Pos, from: f64, b: Pos, to: f64) -> f64 {
        self.motion(a, b) + self.paths.rotation(a, b, from, to) / self.turn_rate
    }

    /// Whether a width is already decided (3σ rule).
    pub fn decided(&self, w: &Width) -> Option<bool> {
        decided(w, self.robot_width)
    }
}

/// Weighted mean of a mixture (m).
pub fn mixture_mean(f: &Feature) -> Vector2<f64> {
    let mut m = Vector2::zeros();
    let mut s = 0.0;
    for h in &f.hypotheses {
        m += h.position.mean * h.weight;
        s += h.weight;
    }
    if s > 0.0 {
        m / s
    } else {
        f.hypotheses
            .first()
            .map(|h| h.position.mean)
            .unwrap_or_default()
    }
}
