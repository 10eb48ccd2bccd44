//! The recurrence of model.md §6 itself: the OR node (the best of the terminal
//! actions and the candidate observations, pruned by their bounds) and the
//! AND node (the expectation over an observation's outcomes), memoised.

use super::*;
use crate::paths::turn;

impl Search<'_> {
    /// Store an OR node's result. Exhaustive search keeps only the root
    /// and the states one observation below it (and the state a plan is
    /// being read for, [`Self::solve_state`]): deeper states are not
    /// shared between parents often enough to pay for their memory, so the
    /// search runs depth-first in memory bounded by the root's candidates
    /// times their outcomes.
    fn remember(&mut self, s: &State, m: Memo) {
        if self.cfg.exhaustive && self.depth(s) > 1 && self.memo_top.as_ref() != Some(s) {
            return;
        }
        self.memo.insert(s.clone(), m);
    }

    /// The optimal value and choice of `s`, solving it if the search did
    /// not keep it (exhaustive search below depth 1).
    pub fn solve_state(&mut self, s: &State) -> Option<(f64, Choice)> {
        if let Some(x) = self.solved(s) {
            return Some(x);
        }
        if !self.cfg.exhaustive {
            return None;
        }
        self.memo_top = Some(s.clone());
        self.or_value(s, f64::INFINITY);
        self.memo_top = None;
        self.solved(s)
    }

    pub(super) fn depth(&self, s: &State) -> usize {
        self.max_obs.saturating_sub(s.obs_left as usize)
    }

    pub(super) fn out_of_time(&mut self) -> bool {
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
    pub(super) fn or_value(&mut self, s: &State, tau: f64) -> Val {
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
            self.remember(s, Memo::Exact(best, choice));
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
                    self.remember(s, Memo::Exact(best, choice));
                    return Val {
                        value: best,
                        exact: true,
                    };
                }
                let lb = best.min(lb_obs);
                self.remember(s, Memo::AtLeast(lb));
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
        let mut progs: FxHashMap<(usize, u32), Vec<TargetCombo>> = FxHashMap::default();
        let mut cands: Vec<(f64, usize, usize)> = Vec::new();
        let mut n_cand = 0u64;
        let mut n_pruned = 0u64;
        // Region pruning: a whole cell of the viewpoint grid is skipped when
        // a lower bound over the cell (distances to the cell's box, the
        // most optimistic resolution of hypotheses) reaches the cut-off.
        // Surviving cells with their bound per target, cheapest first; at
        // the last observation the cut-off tightens as candidates are
        // found, so later cells are checked again before their members.
        let mut groups: Vec<(f64, u64, usize, [f64; MAX_GAPS])> = Vec::new();
        let from = self.heading_of(s);
        if exhaustive {
            groups.push((
                f64::NEG_INFINITY,
                0,
                usize::MAX,
                [f64::NEG_INFINITY; MAX_GAPS],
            ));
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
                let mut per_g = [f64::INFINITY; MAX_GAPS];
                for g in 0..n_g {
                    if count(g) == 0 {
                        continue;
                    }
                    let prog =
                        cell_progs[g].get_or_insert_with(|| self.target_programs(s, g, unresolved));
                    // Every move into the cell to look at g turns at least
                    // from the heading now to the members' arc towards g.
                    let (c, half) = cell.heading_arc[g];
                    let turn_lb = (turn(from, c) - half).max(0.0) / t.turn_rate;
                    per_g[g] =
                        m_lb + t.t_obs + turn_lb + self.cell_bound(prog, g, cell, det_lb, &thr_lb);
                    lb = lb.min(per_g[g]);
                }
                if lb >= cutoff0 {
                    n_cand += n_here;
                    n_pruned += n_here;
                } else {
                    groups.push((lb, n_here, ci, per_g));
                }
            }
            groups.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        let all: Vec<usize> = if exhaustive {
            (0..t.n_v).collect()
        } else {
            Vec::new()
        };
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
        for (cell_lb, n_here, ci, per_g) in groups {
            if cell_lb >= cut {
                n_cand += n_here;
                n_pruned += n_here;
                continue;
            }
            let members = if ci == usize::MAX {
                &all[..]
            } else {
                &t.cells[ci].members[..]
            };
            for &v in members {
                let mut valid_here = 0u64;
                let mut turn_lb = f64::INFINITY;
                for g in (0..n_g).filter(|&g| is_candidate(v, g)) {
                    valid_here += 1;
                    turn_lb = turn_lb.min(turn(from, t.heading[v * n_g + g]));
                }
                if valid_here == 0 {
                    continue;
                }
                n_cand += valid_here;
                // Cheap bound first. Every observation from v costs at least the
                // motion plus the relaxed bound at v plus the observation time,
                // and at least the motion plus the state bound at v (observing
                // from v is one of the choices of the state at v).
                let at_v = if exhaustive {
                    0.0
                } else {
                    (t.t_obs + self.relaxed_worlds(&state_worlds, v))
                        .max(self.eval_worlds(&state_worlds, v))
                };
                if !exhaustive {
                    // The motion includes at least the turn from the heading
                    // now to the nearest heading of a target at v.
                    let c0 = t.motion(p, v) + turn_lb / t.turn_rate + at_v;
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
                    // The cell's bound for this target.
                    if per_g[g] >= cut {
                        n_pruned += 1;
                        continue;
                    }
                    let motion = self.observe_motion(s, p, v, g);
                    // The same bound with the candidate's own turns.
                    if !exhaustive && motion + at_v >= cut {
                        n_pruned += 1;
                        continue;
                    }
                    self.stats.bounds_computed += 1;
                    let newly = t.resolve_mask(v, g, unresolved);
                    let prog = progs
                        .entry((g, newly))
                        .or_insert_with(|| self.target_programs(s, g, newly));
                    match self.bound_from_programs(prog, motion, v, g, cut) {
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
            self.remember(s, Memo::Exact(best, choice));
            Val {
                value: best,
                exact: true,
            }
        } else {
            let lb = best.min(lb_rest).max(tau);
            self.remember(s, Memo::AtLeast(lb));
            Val {
                value: lb,
                exact: false,
            }
        }
    }

    /// Expected cost (s) of observing gap `g` from `v` in `s`; exact when
    /// below `cutoff`, otherwise a lower bound `>= cutoff`.
    pub(super) fn and_value(&mut self, s: &State, v: usize, g: usize, cutoff: f64) -> Val {
        self.stats.and_nodes += 1;
        let t = self.t;
        let p = s.pos as usize;
        let base = self.observe_motion(s, p, v, g) + t.t_obs;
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

    /// Estimated number of observations (AND nodes) an exhaustive search
    /// from `root` evaluates: with `C` candidates at the root and `B`
    /// outcomes per observation on average (both counted),
    /// `Σ_{d=1..D} C^d B^(d−1)` for `D` observations (deeper states are
    /// taken to have as many candidates as the root).
    pub fn exhaustive_estimate(&self, root: &State) -> f64 {
        let t = self.t;
        let n_g = t.n_g();
        let unresolved = self.unresolved_mask(root);
        let (mut c, mut kids) = (0.0f64, 0.0f64);
        for v in 0..t.n_v {
            for g in 0..n_g {
                let [fa, fb] = t.gap_features[g];
                let need = unresolved & ((1 << fa) | (1 << fb));
                if self.gap_status(root, g) == GapStatus::Undecided && t.candidate(v, g, need) {
                    c += 1.0;
                    kids += self.children(root, v, g).len() as f64;
                }
            }
        }
        if c == 0.0 {
            return 0.0;
        }
        let b = kids / c;
        let mut total = 0.0;
        let mut level = c;
        for _ in 0..root.obs_left {
            total += level;
            level *= c * b;
        }
        total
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
}
