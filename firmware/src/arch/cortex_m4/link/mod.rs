//! The Cortex-M4 linker walk: [`link_row_m4`] runs the row's merge walk as
//! one block of assembly ([`walk::walk_m4`]) and does in Rust what the
//! block leaves to it (capacity overflows). The same chains, segments and
//! counters in the same order as the portable walk in `segment::link`.

mod walk;

use crate::config::Thresholds;
use crate::edge::{EdgePoint, Polarity};
use crate::segment::{insert_sorted, Entry, List, Store};
use walk::walk_m4;

/// An active chain (Cortex-M4): the same sums without the last column
/// (in [`Linker`]'s `u_last`), `repr(C)` in this order (64 bytes), which
/// the assembly that adds points and starts chains relies on (`walk_m4`):
/// `svv` 0, `su` 8, `suv` 16, `suu` 24, `n` 32, `sv` 36, `sk` 40, `si` 44
/// and 48, `u_first` 52, `v_first` 56, `v_last` 58, `polarity` 60 (the
/// sums a point adds to in four, four and five consecutive words).
#[cfg(glance_m4)]
#[derive(Clone, Copy, Debug)]
#[repr(C)]
pub(crate) struct Chain {
    pub(crate) svv: u64,
    pub(crate) su: i64,
    pub(crate) suv: i64,
    pub(crate) suu: i64,
    pub(crate) n: u32,
    pub(crate) sv: u32,
    pub(crate) sk: u32,
    /// Sums of the side intensities `[left, right]`, grey levels.
    pub(crate) si: [u32; 2],
    pub(crate) u_first: i32,
    pub(crate) v_first: u16,
    pub(crate) v_last: u16,
    pub(crate) polarity: Polarity,
}

// The offsets `walk_m4`'s assembly uses (Cortex-M4).
#[cfg(glance_m4)]
const _: () = {
    assert!(core::mem::offset_of!(Chain, svv) == 0);
    assert!(core::mem::offset_of!(Chain, su) == 8);
    assert!(core::mem::offset_of!(Chain, suv) == 16);
    assert!(core::mem::offset_of!(Chain, suu) == 24);
    assert!(core::mem::offset_of!(Chain, n) == 32);
    assert!(core::mem::offset_of!(Chain, sv) == 36);
    assert!(core::mem::offset_of!(Chain, sk) == 40);
    assert!(core::mem::offset_of!(Chain, si) == 44 && core::mem::size_of::<[u32; 2]>() == 8);
    assert!(core::mem::offset_of!(Chain, u_first) == 52);
    assert!(core::mem::offset_of!(Chain, v_first) == 56);
    assert!(core::mem::offset_of!(Chain, v_last) == 58);
    assert!(core::mem::offset_of!(Chain, polarity) == 60);
    assert!(core::mem::size_of::<Chain>() == 64);
};

/// The entry after the last one of the row's list on the Cortex-M4: its
/// key `i32::MAX` ends `walk_m4`'s carry runs (no key is above it) and its
/// window scans (no window's end is above it but one at `i32::MAX`, which
/// the walk scans with a bound instead), without a test of the list's end.
#[cfg(glance_m4)]
const SENTINEL: Entry = Entry {
    key: i32::MAX,
    idx: 0,
};

/// The tag bits of a Cortex-M4 [`Entry`] of a chain whose last point is in
/// row `v` with polarity `p`: `v` in bits 16..32, bit 15 set for `Rising`
/// (inverted, so that a same-polarity entry has bit 15 set after `^`).
#[cfg(glance_m4)]
#[inline(always)]
fn m4_tag(v: u16, p: Polarity) -> u32 {
    (v as u32) << 16 | ((p == Polarity::Rising) as u32) << 15
}

/// [`Linker::push_row`]'s merge walk on the Cortex-M4: the host's walk
/// with the entries tagged by [`m4_tag`] (all 16 bits of the last row, so
/// exact for any row order) and the chains' last columns in `u_last`, so
/// that deciding carry-or-finish, the carried entry's new key and the
/// window's free-chain test touch no chain. One block of assembly
/// ([`walk_m4`]) walks the row's edge points: it carries the entries left
/// of each window (finishing short chains), scans the window, adds the
/// point to the chain it picks or starts one, and has the chains to fit
/// finished by a call ([`finish_long`]); it stops for what it leaves here:
/// a full free stack or list ([`carry_one`]), and a start that cannot
/// append or finds no slot.
#[cfg(glance_m4)]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn link_row_m4<const C: usize, const S: usize>(
    chains: &mut [Chain; C],
    u_last: &mut [i32; C],
    store: &mut Store<C, S>,
    old_list: &mut List<C>,
    len: usize,
    new: &mut [Entry; C],
    v: u16,
    edges: &[EdgePoint],
    th: &Thresholds,
    sigma_e2: f32,
    tol: i32,
    gap: u16,
) -> usize {
    let len = len.min(C);
    if edges.is_empty() && len == 0 {
        // Nothing to carry, nothing to link (a blank row).
        return 0;
    }
    // The sentinel after the row's entries.
    match old_list.e.get_mut(len) {
        Some(s) => *s = SENTINEL,
        None => old_list.end = SENTINEL,
    }
    let index = |p: usize, base: usize, size: usize| p.wrapping_sub(base) / size;
    const E: usize = core::mem::size_of::<Entry>();
    const P: usize = core::mem::size_of::<EdgePoint>();
    // The walk's cursors between blocks: the next entry of `old`, the
    // length of `new`, the key of its last entry (`i32::MIN` if none), the
    // next point.
    let (mut i, mut nl, mut last, mut k) = (0usize, 0usize, i32::MIN, 0usize);
    // A chain is finished when `v − v_last > gap`, i.e. `v_last < v −
    // gap`: its entry (last row in bits 16..32) is below `thr`.
    let thr = (v.saturating_sub(gap) as u32) << 16;
    // One block of the walk from the cursors: its result and the cursors
    // after it (a macro: the first block is built outside the loop, so
    // that the Walk is written once per row, not copied from spill slots).
    macro_rules! block {
        () => {{
            // The block's pointers, derived afresh for each block (the code
            // here uses the slices in between): one raw root each for the
            // row's list (with the sentinel), the next row's array and the
            // store (whose fields the block and `finish_long` both write).
            let base = core::ptr::from_mut(&mut *old_list)
                .cast::<Entry>()
                .cast_const();
            let nb = new.as_mut_ptr();
            let sp = core::ptr::from_mut(&mut *store);
            let cp = chains.as_mut_ptr();
            let ctx = FinishCtx::<C, S> {
                store: sp,
                chains: cp,
                th,
                sigma_e2,
            };
            // SAFETY: `sp` comes from `store` (valid, exclusive here): the
            // field addresses only (no read, no reference).
            #[allow(unsafe_code)]
            let (cc, sc, fp, fl, fr) = unsafe {
                (
                    core::ptr::addr_of_mut!((*sp).counters.chains),
                    core::ptr::addr_of_mut!((*sp).counters.rejected_short),
                    core::ptr::addr_of_mut!((*sp).free).cast::<u16>(),
                    core::ptr::addr_of_mut!((*sp).free_len),
                    core::ptr::addr_of_mut!((*sp).fresh),
                )
            };
            let mut w = Walk {
                e_cmp: [(v as u32) << 16, (v as u32) << 16 | 1 << 15],
                p: base.wrapping_add(i),
                pe: base.wrapping_add(len),
                q: nb.wrapping_add(nl),
                last,
                thr,
                u_last: u_last.as_mut_ptr(),
                qe: nb.wrapping_add(C),
                n: C as u32,
                tol,
                v_tag: (v as u32) << 16,
                chains: cp,
                v: v as u32,
                e: edges.as_ptr().wrapping_add(k),
                e_end: edges.as_ptr().wrapping_add(edges.len()),
                chains_counter: cc,
                short_counter: sc,
                free: fp,
                free_len: fl,
                fresh: fr,
                n_min: th.n_min.max(3) as u32,
                qb: nb,
                ctx: core::ptr::from_ref(&ctx).cast::<()>(),
            };
            let r = walk_m4::<C, S>(&mut w);
            (r, w.p as usize, w.q as usize, w.last, w.e as usize)
        }};
    }
    let mut b = block!();
    loop {
        let (r, wp, wq, wlast, we) = b;
        let old = old_list.e.get_mut(..len).unwrap_or(&mut []);
        i = index(wp, old.as_ptr() as usize, E);
        nl = index(wq, new.as_ptr() as usize, E);
        last = wlast;
        if r == 2 {
            break;
        }
        k = index(we, edges.as_ptr() as usize, P);
        if r == 1 {
            // The entry at `i`, left for `carry_one`.
            if let Some(&o) = old.get(i) {
                last = carry_one(o, thr, chains, u_last, store, new, &mut nl, th, sigma_e2);
            }
            i += 1;
            b = block!();
            continue;
        }
        // The point `k` (then the next one): a chain to start (`r == 0`),
        // or the entry at address `r` whose slot is out of range.
        let Some(e) = edges.get(k) else {
            break;
        };
        k += 1;
        let u = e.u_fx;
        let e_tag = m4_tag(v, e.polarity);
        if r != 0 {
            let j = index(r, old.as_ptr() as usize, E);
            if let Some(o) = old.get_mut(j) {
                o.idx = o.slot() as u32 | e_tag;
            }
        } else if let Some(idx) = store.alloc() {
            if let (Some(c), Some(ul)) =
                (chains.get_mut(idx as usize), u_last.get_mut(idx as usize))
            {
                *c = Chain::start(e, v);
                *ul = u;
                insert_sorted!(
                    &mut *new,
                    &mut nl,
                    Entry {
                        key: u,
                        idx: idx as u32 | e_tag,
                    }
                );
                last = new.get(nl.wrapping_sub(1)).map_or(i32::MIN, |e| e.key);
            }
        } else {
            store.counters.chain_overflow = store.counters.chain_overflow.saturating_add(1);
        }
        b = block!();
    }
    // The entries at `i32::MAX` (the block carried those left of it).
    let old = old_list.e.get(..len).unwrap_or(&[]);
    for &o in old.get(i..).unwrap_or(&[]) {
        carry_one(o, thr, chains, u_last, store, new, &mut nl, th, sigma_e2);
    }
    nl
}

/// [`link_row_m4`]'s state for [`walk_m4`] (`repr(C)`: the assembly
/// loads and stores its fields by the offsets checked below).
#[cfg(glance_m4)]
#[repr(C)]
struct Walk {
    /// `e_cmp` of a rising and of a falling point: `v_tag`, and `v_tag |
    /// 1 << 15` (offsets 0, 4; one load indexed by the polarity's byte).
    e_cmp: [u32; 2],
    /// The end of the next row's list so far (8), and the key of its last
    /// entry (its largest; `i32::MIN` if none) (12).
    q: *mut Entry,
    last: i32,
    /// Entries below `thr` are to be finished (16).
    thr: u32,
    /// The chains' last columns, `n` (= `C`) of them (20; `n` at 28).
    u_last: *mut i32,
    /// The end of the next row's array (24).
    qe: *mut Entry,
    n: u32,
    /// The window's half width, 1/[`SUBPIXEL`] px (32).
    tol: i32,
    /// The row `v` in bits 16..32 (36), the chains (40), `v` (44).
    v_tag: u32,
    chains: *mut Chain,
    v: u32,
    /// The next edge point and the end of the row's points (48, 52).
    e: *const EdgePoint,
    e_end: *const EdgePoint,
    /// For a short chain's finish and a chain's start: the counters of
    /// finished and of short chains (56, 60), the free slots' stack and
    /// its length (64, 68), the first never used slot (72), and `N_min`
    /// (at least 3) (76).
    chains_counter: *mut u32,
    short_counter: *mut u32,
    free: *mut u16,
    free_len: *mut usize,
    fresh: *mut usize,
    n_min: u32,
    /// The start of the next row's array (80), for an insertion.
    qb: *mut Entry,
    /// The `FinishCtx<C, S>` for [`finish_long`] (84).
    ctx: *const (),
    /// The next entry of the row's list, and its end (88, 92).
    p: *const Entry,
    pe: *const Entry,
}

/// What [`finish_long`] needs to finish a long chain from inside
/// [`walk_m4`]: the store and the chains (the same raw pointers as the
/// block's), the thresholds and `σ_e²`.
#[cfg(glance_m4)]
struct FinishCtx<'a, const C: usize, const S: usize> {
    store: *mut Store<C, S>,
    chains: *mut Chain,
    th: &'a Thresholds,
    sigma_e2: f32,
}

/// [`walk_m4`]'s call (`BL`, AAPCS) for a chain to finish that is not
/// short: [`Store::finish`] of chain `slot` (`slot < C`, checked again),
/// as [`carry_one`] would, without leaving the block.
#[cfg(glance_m4)]
#[allow(unsafe_code)]
extern "C" fn finish_long<const C: usize, const S: usize>(ctx: *const (), slot: u32) {
    // SAFETY: `ctx` is the `FinishCtx<C, S>` that `link_row_m4` built for
    // the block that calls this (alive on its stack); its `store` and
    // `chains` point at the linker's `Store` and `C` chains, which no
    // reference aliases while the block runs (the block itself does not
    // touch them during the call), so the references made here are
    // exclusive (store) and shared (chains) for the call.
    let ctx = unsafe { &*ctx.cast::<FinishCtx<'_, C, S>>() };
    let store = unsafe { &mut *ctx.store };
    let chains = unsafe { &*ctx.chains.cast::<[Chain; C]>() };
    if let Some(c) = chains.get(slot as usize) {
        store.finish(c, slot as u16, ctx.th, ctx.sigma_e2);
    }
}

#[cfg(glance_m4)]
#[allow(unsafe_code)]
const _: () = {
    use core::mem::offset_of;
    assert!(offset_of!(Walk, e_cmp) == 0 && core::mem::size_of::<[u32; 2]>() == 8);
    assert!(offset_of!(Walk, q) == 8 && offset_of!(Walk, last) == 12);
    assert!(offset_of!(Walk, thr) == 16 && offset_of!(Walk, u_last) == 20);
    assert!(offset_of!(Walk, qe) == 24 && offset_of!(Walk, n) == 28);
    assert!(offset_of!(Walk, tol) == 32 && offset_of!(Walk, v_tag) == 36);
    assert!(offset_of!(Walk, chains) == 40 && offset_of!(Walk, v) == 44);
    assert!(offset_of!(Walk, e) == 48 && offset_of!(Walk, e_end) == 52);
    assert!(offset_of!(Walk, chains_counter) == 56 && offset_of!(Walk, short_counter) == 60);
    assert!(offset_of!(Walk, free) == 64 && offset_of!(Walk, free_len) == 68);
    assert!(offset_of!(Walk, fresh) == 72 && offset_of!(Walk, n_min) == 76);
    assert!(offset_of!(Walk, qb) == 80 && offset_of!(Walk, ctx) == 84);
    assert!(offset_of!(Walk, p) == 88 && offset_of!(Walk, pe) == 92);
    assert!(offset_of!(Entry, key) == 0 && offset_of!(Entry, idx) == 4);
    assert!(core::mem::size_of::<Entry>() == 8);
    // The block reads a point's contrast and sides as one word: the
    // contrast in its low half, the sides in bytes 2 and 3.
    assert!(offset_of!(EdgePoint, contrast) % 4 == 0);
    assert!(offset_of!(EdgePoint, sides) == offset_of!(EdgePoint, contrast) + 2);
    let _types: fn(&EdgePoint) -> (u16, [u8; 2]) = |e| (e.contrast, e.sides);
    // The block reads a point's polarity as its byte: 0 rising, 1 falling.
    // SAFETY: `Polarity` is a one-byte fieldless enum (checked), so the
    // transmute reads its one byte.
    assert!(core::mem::size_of::<Polarity>() == 1);
    assert!(unsafe { core::mem::transmute::<Polarity, u8>(Polarity::Rising) } == 0);
    assert!(unsafe { core::mem::transmute::<Polarity, u8>(Polarity::Falling) } == 1);
};

/// [`link_row_m4`]'s carry of entry `o` when the run leaves it: finish its
/// chain (`idx < thr`) or insert it into `new` (stable, by its new key
/// `u_last[slot]`); returns the key of `new`'s last entry (`i32::MIN` if
/// empty). Out of line: the block leaves only a full free stack or list
/// here, which is rare.
#[cfg(glance_m4)]
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn carry_one<const C: usize, const S: usize>(
    o: Entry,
    thr: u32,
    chains: &[Chain; C],
    u_last: &[i32; C],
    store: &mut Store<C, S>,
    new: &mut [Entry; C],
    nl: &mut usize,
    th: &Thresholds,
    sigma_e2: f32,
) -> i32 {
    let slot = o.slot();
    if o.idx < thr {
        if let Some(c) = chains.get(slot as usize) {
            store.finish(c, slot, th, sigma_e2);
        }
    } else if let Some(&key) = u_last.get(slot as usize) {
        insert_sorted!(new, nl, Entry { key, idx: o.idx });
    }
    new.get(nl.wrapping_sub(1)).map_or(i32::MIN, |e| e.key)
}
