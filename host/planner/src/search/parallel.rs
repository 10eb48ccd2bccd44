//! The parallel branch and bound (model.md §6.7), after the iterative
//! deepening that gives the root its first cut-off: the root's candidates,
//! sorted by bound, are shared out among threads that take the next one in
//! turn; each thread has its own memo and shares the incumbent (the best
//! exact value found so far, never above the best terminal action).
//!
//! The result equals the sequential search's: every candidate is evaluated
//! with a cut-off a relative `TIE` above the incumbent, so a candidate
//! as good as the incumbent is still evaluated exactly, and the chosen
//! candidate is the one of smallest value, ties to the earliest in the
//! sorted order — the sequential search's choice (it replaces its best
//! only by a strictly smaller value). A terminal action keeps its ties,
//! as in the sequential search. The plan is read from the memo of the
//! thread that evaluated the chosen candidate.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering::Relaxed};

use super::expand::{Expanded, Open};
use super::*;

/// Relative margin above the incumbent of the cut-off a thread evaluates
/// a root candidate with (see the module docs).
const TIE: f64 = 1e-14;

impl Stats {
    /// Add the counters of `o` (another thread's) to these.
    fn add(&mut self, o: &Stats) {
        for (a, b) in self
            .candidates_by_depth
            .iter_mut()
            .zip(&o.candidates_by_depth)
        {
            *a += b;
        }
        for (a, b) in self.pruned_by_depth.iter_mut().zip(&o.pruned_by_depth) {
            *a += b;
        }
        self.nodes_expanded += o.nodes_expanded;
        self.memo_hits += o.memo_hits;
        self.and_nodes += o.and_nodes;
        self.bounds_computed += o.bounds_computed;
        self.bound_violations += o.bound_violations;
        self.max_bound_excess = self.max_bound_excess.max(o.max_bound_excess);
    }
}

/// Lower `x` to `v` if `v` is smaller.
fn store_min(x: &AtomicU64, v: f64) {
    let mut cur = x.load(Relaxed);
    while v < f64::from_bits(cur) {
        match x.compare_exchange_weak(cur, v.to_bits(), Relaxed, Relaxed) {
            Ok(_) => break,
            Err(now) => cur = now,
        }
    }
}

impl<'a> Search<'a> {
    /// Solve from the root on `threads` threads (1: [`Self::solve`] on
    /// the calling thread; the exhaustive search always runs on one),
    /// first solving the problem with one observation fewer for the root's
    /// cut-off (iterative deepening, model.md §6.7; not with a deadline).
    /// Returns the optimal expected cost (s) and the search whose memo
    /// holds the chosen plan, with the statistics of every thread of this
    /// search (the shallower problems' searches are not counted).
    pub fn solve_threads(
        t: &'a Tables<'a>,
        cfg: SearchConfig,
        max_obs: usize,
        threads: usize,
    ) -> (f64, Search<'a>) {
        let mut main = Search::new(t, cfg, max_obs);
        // Iterative deepening: the optimum with one observation fewer is
        // the value of a policy allowed here too, an upper bound that
        // prunes from the first candidate on (not with a budget, whose
        // results are not proven).
        if !cfg.exhaustive && cfg.deadline.is_none() && max_obs >= 2 {
            let (u, _) = Self::solve_threads(t, cfg, max_obs - 1, threads);
            main.root_cap = u + u.abs() * 1e-9;
        }
        let root = main.root();
        if threads <= 1 || cfg.exhaustive {
            let v = main.solve(&root);
            return (v, main);
        }
        let Open {
            best: terminal,
            choice: terminal_choice,
            cands,
            n_cand,
            n_pruned,
            depth,
        } = match main.expand(&root, f64::INFINITY) {
            Expanded::Done(v) => {
                main.finish_stats();
                return (v.value, main);
            }
            Expanded::Open(o) => o,
        };
        let incumbent = AtomicU64::new(terminal.min(main.root_cap).to_bits());
        let next = AtomicUsize::new(0);
        let n_threads = threads.min(cands.len()).max(1);
        let workers: Vec<(Search<'a>, Vec<(usize, Val)>)> = std::thread::scope(|sc| {
            let handles: Vec<_> = (0..n_threads)
                .map(|_| {
                    sc.spawn(|| {
                        let mut w = Search::new(t, cfg, max_obs);
                        let mut done = Vec::new();
                        loop {
                            let i = next.fetch_add(1, Relaxed);
                            let Some(&(b, v, g)) = cands.get(i) else {
                                break;
                            };
                            let cur = f64::from_bits(incumbent.load(Relaxed));
                            let cutoff = cur + cur.abs() * TIE;
                            // Sorted by bound: every later candidate is
                            // pruned too.
                            if b >= cutoff || w.timed_out {
                                break;
                            }
                            let q = w.and_value(&root, v, g, cutoff);
                            if q.exact {
                                store_min(&incumbent, q.value);
                            }
                            done.push((i, q));
                        }
                        (w, done)
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .collect()
        });
        // The smallest exact value, ties to the earliest candidate; a
        // terminal action keeps its ties.
        let (mut best, mut choice) = (terminal, terminal_choice);
        let mut win: Option<(usize, usize)> = None;
        let mut evaluated = 0u64;
        for (wi, (_, done)) in workers.iter().enumerate() {
            evaluated += done.len() as u64;
            for &(i, q) in done {
                let earlier = win.is_some_and(|(_, j)| q.value == best && i < j);
                if q.exact && (q.value < best || earlier) {
                    best = q.value;
                    win = Some((wi, i));
                }
            }
        }
        if let Some((_, i)) = win {
            let (_, v, g) = cands[i];
            choice = Choice::Observe(v, g);
        }
        if best > main.root_cap {
            // Nothing found below the cap (only possible by rounding).
            let mut again = Search::new(t, cfg, max_obs);
            let v = again.solve(&root);
            return (v, again);
        }
        let mut stats = main.stats.clone();
        stats.candidates_by_depth[depth] += n_cand;
        stats.pruned_by_depth[depth] += n_pruned + cands.len() as u64 - evaluated;
        let mut timed_out = main.timed_out;
        for (w, _) in &workers {
            stats.add(&w.stats);
            timed_out |= w.timed_out;
        }
        let mut out = match win {
            Some((wi, _)) => workers.into_iter().nth(wi).map_or(main, |(w, _)| w),
            None => main,
        };
        out.remember(&root, Memo::Exact(best, choice));
        out.stats = stats;
        out.timed_out = timed_out;
        out.finish_stats();
        (best, out)
    }
}
