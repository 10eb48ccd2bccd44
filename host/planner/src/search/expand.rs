//! The expansion of an OR node (model.md §6.7): its best terminal action,
//! then its candidate observations through the cheap bounds (cells of the
//! viewpoint grid, each viewpoint, each candidate's staged bounds), sorted
//! by bound for [`Search::or_value`] (or the parallel root,
//! [`super::parallel`]) to evaluate.

use super::*;
use crate::paths::turn;

/// A cell of the viewpoint grid with candidates: its bound (the smallest
/// over its targets), its candidates, its index, its bound per target.
pub(super) type Group = (f64, u64, usize, [f64; MAX_GAPS]);

/// An OR node after its expansion.
pub(super) enum Expanded {
    /// Answered without evaluating any observation.
    Done(Val),
    /// Candidates left to evaluate.
    Open(Open),
}

/// An expanded OR node's candidates: `(bound, viewpoint, gap)` sorted by
/// bound, the best action so far, the counts for the statistics.
pub(super) struct Open {
    pub(super) best: f64,
    pub(super) choice: Choice,
    pub(super) cands: Vec<(f64, usize, usize)>,
    pub(super) n_cand: u64,
    pub(super) n_pruned: u64,
    pub(super) depth: usize,
}

impl Search<'_> {
    /// Expand the OR node `s` under the cut-off `tau`.
    #[allow(clippy::needless_range_loop)]
    pub(super) fn expand(&mut self, s: &State, tau: f64) -> Expanded {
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
            return Expanded::Done(Val {
                value: best,
                exact: true,
            });
        }
        if !exhaustive {
            // Every observation costs at least the observation time plus the
            // relaxed bound (which is at least the clairvoyant one).
            let lb_obs = t.t_obs + self.clairvoyant(&status, p).max(self.relaxed_bound(s, p));
            let cut = tau.min(best);
            if lb_obs >= cut {
                if best < tau {
                    self.remember(s, Memo::Exact(best, choice));
                    return Expanded::Done(Val {
                        value: best,
                        exact: true,
                    });
                }
                let lb = best.min(lb_obs);
                self.remember(s, Memo::AtLeast(lb));
                return Expanded::Done(Val {
                    value: lb,
                    exact: false,
                });
            }
        }
        self.stats.nodes_expanded += 1;
        let depth = self.depth(s).min(self.stats.candidates_by_depth.len() - 1);
        let unresolved = self.unresolved_mask(s);
        // At the root, the cap of an upper bound known beforehand.
        let cap = if self.depth(s) == 0 {
            self.root_cap
        } else {
            f64::INFINITY
        };
        let cutoff0 = if exhaustive {
            f64::INFINITY
        } else {
            tau.min(best).min(cap)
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
        let mut groups: Vec<Group> = Vec::new();
        let from = self.heading_of(s);
        if exhaustive {
            groups.push((
                f64::NEG_INFINITY,
                0,
                usize::MAX,
                [f64::NEG_INFINITY; MAX_GAPS],
            ));
        } else {
            let (c, pr) = self.cell_groups(s, &status, unresolved, cutoff0, &mut groups);
            n_cand += c;
            n_pruned += pr;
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
                        Some(b) if last_level && b < cut && self.open_none(s, g) == 0 => {
                            best = b;
                            choice = Choice::Observe(v, g);
                            cut = tau.min(best).min(cap);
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
        Expanded::Open(Open {
            best,
            choice,
            cands,
            n_cand,
            n_pruned,
            depth,
        })
    }

    /// The cells of the viewpoint grid holding candidates of `s`, with
    /// their lower bound (the smallest over their targets) and per target,
    /// pushed to `groups` unless the bound reaches `cutoff0`; returns the
    /// candidates of the cells it pruned (counted, pruned).
    pub(super) fn cell_groups(
        &self,
        s: &State,
        status: &[GapStatus],
        unresolved: u32,
        cutoff0: f64,
        groups: &mut Vec<Group>,
    ) -> (u64, u64) {
        let t = self.t;
        let n_g = t.n_g();
        let p = s.pos as usize;
        let from = self.heading_of(s);
        let (mut n_cand, mut n_pruned) = (0, 0);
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
            let m_lb = t.cell_motion(cell, p);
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
                per_g[g] = m_lb + t.t_obs + turn_lb + self.cell_bound(prog, g, cell);
                lb = lb.min(per_g[g]);
            }
            if lb >= cutoff0 {
                n_cand += n_here;
                n_pruned += n_here;
            } else {
                groups.push((lb, n_here, ci, per_g));
            }
        }
        (n_cand, n_pruned)
    }
}
