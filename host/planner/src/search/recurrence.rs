//! The recurrence of model.md §6 itself: the OR node (the best of the terminal
//! actions and the candidate observations, pruned by their bounds) and the
//! AND node (the expectation over an observation's outcomes), memoised.

use super::expand::{Expanded, Open};
use super::*;

impl Search<'_> {
    /// Store an OR node's result. Exhaustive search keeps only the root
    /// and the states one observation below it (and the state a plan is
    /// being read for, [`Self::solve_state`]): deeper states are not
    /// shared between parents often enough to pay for their memory, so the
    /// search runs depth-first in memory bounded by the root's candidates
    /// times their outcomes.
    pub(super) fn remember(&mut self, s: &State, m: Memo) {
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
        let exhaustive = self.cfg.exhaustive;
        let Open {
            mut best,
            mut choice,
            cands,
            n_cand,
            mut n_pruned,
            depth,
        } = match self.expand(s, tau) {
            Expanded::Done(v) => return v,
            Expanded::Open(o) => o,
        };
        let cap = if depth == 0 {
            self.root_cap
        } else {
            f64::INFINITY
        };
        let mut lb_rest = f64::INFINITY;
        for (idx, &(b, v, g)) in cands.iter().enumerate() {
            let cutoff = if exhaustive {
                f64::INFINITY
            } else {
                tau.min(best).min(cap)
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
        let mut r = self.or_value(root, f64::INFINITY);
        if r.value > self.root_cap {
            // Nothing found below the cap (only possible by rounding): the
            // search again without it.
            self.root_cap = f64::INFINITY;
            self.memo.remove(root);
            r = self.or_value(root, f64::INFINITY);
        }
        self.finish_stats();
        r.value
    }

    /// Compute the pruned fractions of the statistics from their counts.
    pub(super) fn finish_stats(&mut self) {
        for d in 0..self.stats.candidates_by_depth.len() {
            let c = self.stats.candidates_by_depth[d];
            self.stats.pruned_fraction_by_depth[d] = if c > 0 {
                self.stats.pruned_by_depth[d] as f64 / c as f64
            } else {
                0.0
            };
        }
    }
}
