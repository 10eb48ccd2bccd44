//! Lower bounds of the search (the assumption of perfect sensor
//! information, see `docs/planner.md`): the worlds of a state, their
//! clairvoyant costs, and the bound programs of a candidate observation.

use super::*;

/// Bound programs of one joint hypothesis of a target's features.
#[derive(Clone, Debug)]
pub(super) struct TargetCombo {
    pub(super) weight: f64,
    pub(super) ha: usize,
    pub(super) hb: usize,
    pub(super) settled: Option<bool>,
    pub(super) measured: Option<Width>,
    pub(super) p_star: f64,
    pub(super) pass: Vec<World>,
    pub(super) imp: Vec<World>,
    pub(super) und: Vec<World>,
    /// Whether the target is still worth observing in some world of `und`
    /// (otherwise the undecided slices' caps do not enter the bound).
    pub(super) caps_matter: bool,
    /// When the child has exactly one observation left: the smallest
    /// predicted variance (m²) of any viewpoint for the target under
    /// `(ha, hb)` (eq. 5's `P_passable` at it caps the slices further).
    pub(super) best_var: Option<f64>,
}

impl Search<'_> {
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
                                    q[g] = q[g].min(passable(&w, var, t.robot_width));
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
        // The options known now are the same in every world (a gap known
        // passable is passable under every remaining hypothesis), and so is
        // the decision to observe before the world is known: the bound is
        // `min(direct, t_obs + Σ_worlds weight · fill)`, each world's fill
        // the cheapest end it allows after the observation.
        let direct = match worlds.first() {
            Some(w) => thr
                .iter()
                .enumerate()
                .filter(|(g, _)| w.direct & (1 << g) != 0)
                .fold(det, |d, (_, c)| d.min(*c)),
            None => return 0.0,
        };
        if worlds.iter().all(|w| w.plus_t == 0) {
            // Nothing to observe for: the best terminal action (weighted,
            // as the exact value of the last level sums it).
            return worlds.iter().map(|w| w.weight * direct).sum();
        }
        let mut total = 0.0;
        for w in worlds {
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
            total += w.weight * acc;
        }
        direct.min(t.t_obs + total)
    }

    /// Expected lower bound (s) of a set of worlds at position `p`.
    #[inline]
    pub fn eval_worlds(&self, worlds: &[World], p: Pos) -> f64 {
        self.eval_worlds_with(worlds, p, None)
    }

    /// Like [`Self::state_bound`] with undecided gaps free of the extra
    /// observation: every candidate observation at `s` costs at least the
    /// observation time plus this (triangle inequality).
    pub(super) fn relaxed_bound(&self, s: &State, p: Pos) -> f64 {
        self.relaxed_worlds(&self.worlds(s), p)
    }

    /// [`Self::relaxed_bound`] on prebuilt worlds.
    pub(super) fn relaxed_worlds(&self, worlds: &[World], p: Pos) -> f64 {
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
    pub(super) fn target_programs(&self, s: &State, g: usize, newly: u32) -> Vec<TargetCombo> {
        let t = self.t;
        let [fa, fb] = t.gap_features[g];
        let mut mask = newly & self.unresolved_mask(s);
        for f in [fa, fb] {
            if self.hyp_of(s, f).is_none() {
                mask |= 1 << f;
            }
        }
        let mut out = Vec::new();
        // The look settles the target's "none of these" (model.md §6.10);
        // the bound keeps only the branches in which no edge is none.
        let open = self.open_none(s, g);
        for_each_combo(t, mask, |w, assign| {
            let mut base = s.clone();
            base.obs_left = s.obs_left.saturating_sub(1);
            base.settled_none |= open;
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
    pub(super) fn slice_caps(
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
    pub(super) fn cell_bound(
        &self,
        progs: &[TargetCombo],
        g: usize,
        cell: &crate::tables::Cell,
    ) -> f64 {
        let (det, thr) = (cell.detour_lb, &cell.through_lb[..]);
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
                            Some(w) => passable(&w, var, self.t.robot_width).min(c.p_star),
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
    pub(super) fn bound_from_programs(
        &self,
        progs: &[TargetCombo],
        motion: f64,
        v: usize,
        g: usize,
        cutoff: f64,
    ) -> Option<f64> {
        let t = self.t;
        let base = motion + t.t_obs;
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
    pub(super) fn programs_expectation(
        &self,
        progs: &[TargetCombo],
        v: usize,
        g: usize,
        exact: bool,
    ) -> f64 {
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
                            Some(w) => self.outcome_of(&w, t.obs_var[k]),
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

    /// Lower bound (s) of observing gap `g` from `v` at state `s` from
    /// position `p`: motion + observation time + the expectation over
    /// the AND node's edges of [`Self::state_bound`] of each child. The
    /// undecided slices share one bound, so they are not enumerated.
    pub fn candidate_bound(&self, s: &State, p: Pos, v: usize, g: usize) -> f64 {
        let newly = self.t.resolve_mask(v, g, self.unresolved_mask(s));
        let progs = self.target_programs(s, g, newly);
        self.bound_from_programs(&progs, self.observe_motion(s, p, v, g), v, g, f64::INFINITY)
            .unwrap_or(f64::INFINITY)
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
