//! The linker walks: each row's edge points continue the nearest free
//! chain of their polarity within the window or start one, and chains
//! that miss more than `G` rows are finished (the portable walk here; the
//! Cortex-M4's in `arch::cortex_m4::link`).

use super::fit::{Chain, Store};
#[cfg(not(glance_m4))]
use super::MAX_ROWS;
use super::{LinkCounters, Segment};
#[cfg(glance_m4)]
use crate::arch::cortex_m4::link::link_row_m4;
use crate::config::Thresholds;
use crate::edge::{EdgePoint, Polarity, SUBPIXEL};

/// Linker and segment store of one camera: at most `C` active chains, `S`
/// segments per frame.
#[derive(Clone, Debug)]
pub struct Linker<const C: usize, const S: usize> {
    chains: [Chain; C],
    /// Two lists of active chains (sorted by key = last column at the
    /// start of a row): `cur` is this row's, the other one is built for the
    /// next row; they swap roles instead of being copied.
    lists: [List<C>; 2],
    cur: usize,
    order_len: usize,
    store: Store<C, S>,
    /// Last column of the chain in each slot, 1/[`SUBPIXEL`] px (the
    /// Cortex-M4 walk: a carried chain's new key is one load from here).
    #[cfg(glance_m4)]
    u_last: [i32; C],
    /// Largest row pushed since the reset (hosts): the entries' tags (row
    /// modulo 2^12) decide exactly while rows do not decrease and stay
    /// below [`MAX_ROWS`].
    #[cfg(not(glance_m4))]
    v_max: u16,
}

/// An active chain in a row's list: its last column (1/[`SUBPIXEL`] px)
/// and its slot.
#[derive(Clone, Copy, Debug)]
#[cfg_attr(glance_m4, repr(C))]
pub(crate) struct Entry {
    pub(crate) key: i32,
    /// The slot and the chain's last row and polarity, so that the row's
    /// walk decides carry-or-finish and the window's candidates from the
    /// entry alone. Hosts: the slot in the low 16 bits, the last row
    /// modulo 2^12 in bits 16..28, the polarity in bit 28 (`Falling`).
    /// Cortex-M4: the slot in bits 0..15, the polarity in bit 15, the
    /// last row (all 16 bits) in bits 16..32 (see `m4_tag`).
    pub(crate) idx: u32,
}

impl Entry {
    /// The chain's slot.
    #[cfg(not(glance_m4))]
    #[inline(always)]
    pub(crate) fn slot(&self) -> u16 {
        self.idx as u16
    }

    /// The chain's slot.
    #[cfg(glance_m4)]
    #[inline(always)]
    pub(crate) fn slot(&self) -> u16 {
        (self.idx & 0x7fff) as u16
    }
}

/// A row's list of active chains: entries `e[..len]` (sorted by key), and
/// on the Cortex-M4 room for one more after them, `e[len]` or `end` (so
/// `repr(C)`), where the walk writes its sentinel (`SENTINEL`, in `arch::cortex_m4::link`).
#[derive(Clone, Debug)]
#[repr(C)]
pub(crate) struct List<const C: usize> {
    pub(crate) e: [Entry; C],
    #[cfg(glance_m4)]
    pub(crate) end: Entry,
}

impl<const C: usize> List<C> {
    /// All zero bytes (so a linker is; the walk writes the sentinel).
    pub(crate) const EMPTY: List<C> = List {
        e: [Entry { key: 0, idx: 0 }; C],
        #[cfg(glance_m4)]
        end: Entry { key: 0, idx: 0 },
    };
}

/// The tag bits of an [`Entry`] of a chain whose last point is in row `v`
/// with polarity `p` (`v < MAX_ROWS = 2^12`).
#[cfg(not(glance_m4))]
#[inline(always)]
pub(crate) fn entry_tag(v: u16, p: Polarity) -> u32 {
    ((v as u32 & 0xfff) | ((p == Polarity::Falling) as u32) << 12) << 16
}

/// Insert the entry `$e` into the sorted list `$list[..*$nl]` after every
/// entry whose key is at most its key (stable), growing the list by one.
/// At most one entry per chain slot, so `*$nl < C` always holds; a full
/// list is left as it is. (A macro: the walks' closures expand it in place,
/// which the host's walk measured faster than a call.)
macro_rules! insert_sorted {
    ($list:expr, $nl:expr, $e:expr) => {{
        let (list, nl, e): (&mut [Entry; C], &mut usize, Entry) = ($list, $nl, $e);
        if *nl < C {
            let mut b = *nl;
            while let Some(&prev) = b.checked_sub(1).and_then(|p| list.get(p)) {
                if prev.key <= e.key {
                    break;
                }
                if let Some(slot) = list.get_mut(b) {
                    *slot = prev;
                }
                b -= 1;
            }
            if let Some(slot) = list.get_mut(b) {
                *slot = e;
            }
            *nl += 1;
        }
    }};
}
#[cfg(glance_m4)]
pub(crate) use insert_sorted;

pub(crate) const EMPTY_SEGMENT: Segment = Segment {
    v_top: 0,
    v_bot: 0,
    n: 0,
    polarity: Polarity::Rising,
    u_mean: 0.0,
    v_mean: 0.0,
    slope: 0.0,
    s_vv: 0.0,
    rms: 0.0,
    contrast: 0.0,
    sides: [0.0, 0.0],
    var_edge: 0.0,
};

impl<const C: usize, const S: usize> Default for Linker<C, S> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const C: usize, const S: usize> Linker<C, S> {
    const CHECK: () = assert!(C <= u16::MAX as usize, "chain capacity must fit u16");
    /// The Cortex-M4 entries hold the slot in 15 bits.
    #[cfg(glance_m4)]
    const CHECK_M4: () = assert!(C <= 1 << 15, "chain capacity must fit 15 bits");

    /// An empty linker (cheap, `const`).
    pub const fn new() -> Self {
        #[allow(clippy::let_unit_value)]
        let _ = Self::CHECK;
        #[cfg(glance_m4)]
        #[allow(clippy::let_unit_value)]
        let _ = Self::CHECK_M4;
        Self {
            chains: [Chain::EMPTY; C],
            lists: [List::EMPTY; 2],
            cur: 0,
            order_len: 0,
            #[cfg(glance_m4)]
            u_last: [0; C],
            #[cfg(not(glance_m4))]
            v_max: 0,
            store: Store {
                free: [0; C],
                free_len: 0,
                fresh: 0,
                segments: [EMPTY_SEGMENT; S],
                seg_len: 0,
                counters: LinkCounters::ZERO,
            },
        }
    }

    /// Forget all chains, segments and counters (in place, O(1)).
    pub fn reset(&mut self) {
        self.order_len = 0;
        #[cfg(not(glance_m4))]
        {
            self.v_max = 0;
        }
        let st = &mut self.store;
        st.free_len = 0;
        st.fresh = 0;
        st.seg_len = 0;
        st.counters = LinkCounters::default();
    }

    /// Segments accepted so far in this frame.
    pub fn segments(&self) -> &[Segment] {
        self.store.segments.get(..self.store.seg_len).unwrap_or(&[])
    }

    /// Counters of this frame.
    pub fn counters(&self) -> LinkCounters {
        self.store.counters
    }

    /// Number of active chains.
    pub fn active(&self) -> usize {
        self.order_len
    }

    /// Link the edge points of row `v` (increasing column order);
    /// `dropped` edge points of this row did not fit the caller's buffer.
    ///
    /// One merge walk over the edge points and this row's chain list
    /// (sorted by last column): chains left of an edge point's window are
    /// carried to the next row's list (or finished after more than `G`
    /// missed rows), the nearest free chain of the same polarity within
    /// the window takes the point, else it starts a chain. Entries go into
    /// the next row's list by insertion (stable; the list is nearly sorted,
    /// so this is O(1) per entry).
    pub fn push_row(
        &mut self,
        v: u16,
        edges: &[EdgePoint],
        th: &Thresholds,
        sigma_e2: f32,
        dropped: u32,
    ) {
        #[cfg(not(glance_m4))]
        let tags = {
            let exact = v < MAX_ROWS as u16 && v >= self.v_max;
            self.v_max = self.v_max.max(v);
            exact
        };
        let Self {
            chains,
            lists,
            cur,
            order_len,
            store,
            #[cfg(glance_m4)]
            u_last,
            ..
        } = self;
        let counters = &mut store.counters;
        counters.edges_dropped = counters.edges_dropped.saturating_add(dropped);
        counters.edges = counters
            .edges
            .saturating_add(dropped)
            .saturating_add(edges.len().min(u32::MAX as usize) as u32);
        // ±link_tol px in 1/SUBPIXEL px (NaN and negative act as 0).
        let tol = (th.link_tol.clamp(0.0, 8.0) * SUBPIXEL as f32) as i32;
        let gap = th.gap as u16;
        #[cfg(not(glance_m4))]
        {
            let [l0, l1] = lists;
            let (old, new) = if *cur == 0 { (l0, l1) } else { (l1, l0) };
            let (old, new) = (&mut old.e[..(*order_len).min(C)], &mut new.e);
            let nl = if tags {
                link_row_host::<C, S, true>(
                    chains, store, old, new, v, edges, th, sigma_e2, tol, gap,
                )
            } else {
                link_row_host::<C, S, false>(
                    chains, store, old, new, v, edges, th, sigma_e2, tol, gap,
                )
            };
            *cur ^= 1;
            *order_len = nl;
        }
        #[cfg(glance_m4)]
        {
            let [l0, l1] = lists;
            let (old, new) = if *cur == 0 { (l0, l1) } else { (l1, l0) };
            let len = (*order_len).min(C);
            let nl = link_row_m4::<C, S>(
                chains, u_last, store, old, len, &mut new.e, v, edges, th, sigma_e2, tol, gap,
            );
            *cur ^= 1;
            *order_len = nl;
        }
    }

    /// Finish every active chain (end of frame).
    pub fn flush(&mut self, th: &Thresholds, sigma_e2: f32) {
        let n = self.order_len.min(C);
        self.order_len = 0;
        let list = if self.cur == 0 {
            &self.lists[0].e
        } else {
            &self.lists[1].e
        };
        for o in &list[..n] {
            let idx = o.slot();
            if let Some(c) = self.chains.get(idx as usize) {
                self.store.finish(c, idx, th, sigma_e2);
            }
        }
    }
}

/// [`Linker::push_row`]'s merge walk on hosts: the same walk, with the
/// carry-or-finish decision and the window's free-chain test made from the
/// tagged entries when `TAGS` (no chain read before those branches; the
/// chain is read for its new key, a finish, or the point's sums), and a
/// window of at most two entries (the usual case) compared by selects.
/// Without `TAGS` (rows pushed out of order or beyond [`MAX_ROWS`]) the
/// decisions read the chains; the tags are kept either way.
#[cfg(not(glance_m4))]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn link_row_host<const C: usize, const S: usize, const TAGS: bool>(
    chains: &mut [Chain; C],
    store: &mut Store<C, S>,
    old: &mut [Entry],
    new: &mut [Entry; C],
    v: u16,
    edges: &[EdgePoint],
    th: &Thresholds,
    sigma_e2: f32,
    tol: i32,
    gap: u16,
) -> usize {
    let mut nl = 0usize;
    // Stable insertion into the next row's list.
    let insert = |new: &mut [Entry; C], nl: &mut usize, e: Entry| insert_sorted!(new, nl, e);
    // Carry entry `o` to the next row's list (key: its chain's last
    // column, this row's point if it took one), or finish its chain.
    let carry = |o: Entry,
                 chains: &[Chain; C],
                 store: &mut Store<C, S>,
                 new: &mut [Entry; C],
                 nl: &mut usize| {
        let Some(c) = chains.get(o.slot() as usize) else {
            return;
        };
        let v_last = if TAGS {
            ((o.idx >> 16) & 0xfff) as u16
        } else {
            c.v_last
        };
        if v.saturating_sub(v_last) > gap {
            store.finish(c, o.slot(), th, sigma_e2);
        } else {
            insert(
                new,
                nl,
                Entry {
                    key: c.u_last,
                    idx: o.idx,
                },
            );
        }
    };
    let mut i = 0usize;
    for e in edges {
        let (lo, hi) = (e.u_fx - tol, e.u_fx + tol);
        // Chains entirely left of the window can no longer be continued.
        while let Some(&o) = old.get(i) {
            if o.key >= lo {
                break;
            }
            carry(o, chains, store, new, &mut nl);
            i += 1;
        }
        // Nearest free chain (not yet extended in this row) of the same
        // polarity within the window (first in list order on ties).
        let e_tag = entry_tag(v, e.polarity);
        let free_at = |o: &Entry| {
            if TAGS {
                // Same polarity (bit 28 of `x` clear) and last row not `v`
                // (bits 16..28 of `x` not all clear), without a branch.
                let x = (o.idx ^ e_tag) & (0x1fff << 16);
                x.wrapping_sub(1 << 16) < 0xfff << 16
            } else {
                chains
                    .get(o.slot() as usize)
                    .is_some_and(|c| c.polarity == e.polarity && c.v_last != v)
            }
        };
        const NONE: Entry = Entry {
            key: i32::MAX,
            idx: 0,
        };
        let at = |k: usize| old.get(k).copied().unwrap_or(NONE);
        let (c0, c1) = (at(i), at(i + 1));
        let best = if c1.key > hi {
            if (c0.key <= hi) & free_at(&c0) {
                Some(i)
            } else {
                None
            }
        } else if at(i + 2).key > hi {
            // At most two entries in the window: by selects.
            let ok0 = (c0.key <= hi) & free_at(&c0);
            let ok1 = (c1.key <= hi) & free_at(&c1);
            let pick1 = ok1 & (!ok0 | (c1.key.abs_diff(e.u_fx) < c0.key.abs_diff(e.u_fx)));
            let j = i + pick1 as usize;
            if ok0 | ok1 {
                Some(j)
            } else {
                None
            }
        } else {
            let mut best = None;
            let mut best_d = i32::MAX;
            for (j, o) in old.iter().enumerate().skip(i) {
                if o.key > hi {
                    break;
                }
                let d = (o.key - e.u_fx).abs();
                if d < best_d && free_at(o) {
                    best = Some(j);
                    best_d = d;
                }
            }
            best
        };
        if let Some(o) = best.and_then(|j| old.get_mut(j)) {
            if let Some(c) = chains.get_mut(o.slot() as usize) {
                c.add(e, v);
            }
            o.idx = o.slot() as u32 | e_tag;
        } else if let Some(idx) = store.alloc() {
            if let Some(c) = chains.get_mut(idx as usize) {
                *c = Chain::start(e, v);
                insert(
                    new,
                    &mut nl,
                    Entry {
                        key: e.u_fx,
                        idx: idx as u32 | e_tag,
                    },
                );
            }
        } else {
            store.counters.chain_overflow = store.counters.chain_overflow.saturating_add(1);
        }
    }
    for &o in old.get(i..).unwrap_or(&[]) {
        carry(o, chains, store, new, &mut nl);
    }
    nl
}
