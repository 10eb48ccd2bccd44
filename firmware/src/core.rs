//! The streaming stereo pipeline: rows in, mixtures out (model.md §2–§3).
//!
//! ```text
//! begin(frame_id) ─► push_rows(left, right) × H ─► finish(sink) ─► Summary
//!                      │ edges → chains → segments   │ match every left segment,
//!                      │ (per camera, per row)       │ one Mixture each into `sink`
//! ```
//!
//! [`StereoCore`] owns all memory (no heap): two [`Linker`]s sized by the
//! const generics. It is `const`-constructible for a `static` on a board and
//! [`begin`](StereoCore::begin) resets it in place, so no large temporary is
//! ever built on a small stack.

use crate::config::{Config, Rig, Thresholds};
use crate::edge::{scan_row, EdgePoint};
use crate::matching::{
    best_left_scores_kept, best_left_scores_lent, match_segment_found_into,
    match_segment_kept_into, match_segment_replay_into, Candidate, CandidateCache, ColumnIndex,
    Mixture, NoneModel, Support,
};
use crate::segment::{LinkCounters, Linker, Segment, MAX_ROWS, MAX_WIDTH};

/// Receiver of the mixtures of a frame (a frame writer on a board, a
/// collector in tests and on the host).
pub trait MixtureSink {
    /// Error of the sink (e.g. the serial writer's).
    type Error;
    /// Take one mixture.
    fn mixture(&mut self, m: &Mixture) -> Result<(), Self::Error>;
}

/// A sink that collects up to `N` mixtures (tests, host tools).
impl<const N: usize> MixtureSink for heapless::Vec<Mixture, N> {
    type Error = Mixture;
    fn mixture(&mut self, m: &Mixture) -> Result<(), Mixture> {
        self.push(m.clone())
    }
}

/// A sink that forwards to a closure.
pub struct FnSink<F>(pub F);

impl<E, F: FnMut(&Mixture) -> Result<(), E>> MixtureSink for FnSink<F> {
    type Error = E;
    fn mixture(&mut self, m: &Mixture) -> Result<(), E> {
        (self.0)(m)
    }
}

/// Count mixture `m` of a frame into `counters` and `summary` and hand it
/// to `sink` (a refusal is counted).
fn emit<M: MixtureSink>(
    th: &Thresholds,
    counters: &mut Counters,
    summary: &mut Summary,
    sink: &mut M,
    m: &mut Mixture,
) {
    m.p_none = th.none.p_none(m, th);
    let dropped = (m.candidates as u32).saturating_sub(m.hypotheses.len() as u32);
    counters.candidates_dropped = counters.candidates_dropped.saturating_add(dropped);
    if m.hypotheses.is_empty() {
        counters.unmatched = counters.unmatched.saturating_add(1);
    }
    summary.mixtures = summary.mixtures.saturating_add(1);
    summary.hypotheses = summary.hypotheses.saturating_add(m.hypotheses.len() as u32);
    if sink.mixture(m).is_err() {
        counters.sink_errors = counters.sink_errors.saturating_add(1);
    }
}

/// Why a pair of rows was refused. Nothing panics; every refusal is also
/// counted in [`Counters`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum RowError {
    /// A row's length is not the core's width `W` (lengths given).
    WrongLength {
        /// Length of the left row, bytes.
        left: usize,
        /// Length of the right row, bytes.
        right: usize,
    },
    /// No frame is open ([`StereoCore::begin`] was not called).
    NotStarted,
    /// The frame already has [`MAX_ROWS`] rows.
    TooManyRows,
}

/// Counters of one frame (reported in `ObservationEnd`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Counters {
    /// Row pairs accepted.
    pub rows: u32,
    /// Row pairs refused for a wrong length.
    pub rows_bad_length: u32,
    /// Row pairs refused beyond [`MAX_ROWS`] or outside a frame.
    pub rows_refused: u32,
    /// Left camera linker counters.
    pub left: LinkCounters,
    /// Right camera linker counters.
    pub right: LinkCounters,
    /// Candidate matches that passed the gates but were not among the `K`
    /// best (or whose weight was 0, see `Mixture::drop_weightless`).
    pub candidates_dropped: u32,
    /// Left segments without any candidate match (their mixture has no
    /// hypothesis).
    pub unmatched: u32,
    /// Mixtures the sink refused.
    pub sink_errors: u32,
}

impl Counters {
    /// Total of all overflow counters (edges, chains, segments), both
    /// cameras.
    pub fn overflows(&self) -> u32 {
        self.left
            .edges_dropped
            .saturating_add(self.right.edges_dropped)
            .saturating_add(self.left.chain_overflow)
            .saturating_add(self.left.segment_overflow)
            .saturating_add(self.right.chain_overflow)
            .saturating_add(self.right.segment_overflow)
    }
}

/// What [`StereoCore::finish`] reports about a frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Summary {
    /// Frame identifier given to [`StereoCore::begin`].
    pub frame_id: u32,
    /// Segments found in the left image.
    pub segments_left: u16,
    /// Segments found in the right image.
    pub segments_right: u16,
    /// Mixtures emitted (one per left segment, including those the sink
    /// refused).
    pub mixtures: u16,
    /// Hypotheses in the emitted mixtures.
    pub hypotheses: u32,
    /// Frame counters.
    pub counters: Counters,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    Idle,
    Open,
}

/// The stereo core for `W`-pixel rows, at most `C` active chains and `S`
/// segments per camera, and `P` candidate-cache slots (default 0: none;
/// the host's full-size evaluation keeps the uniqueness pass's candidates
/// for the matching pass, with the same mixtures; with `P = 0` and the
/// support off, the support's memory keeps them instead, see
/// `match_lent`). See the crate docs for the data flow.
#[derive(Clone, Debug)]
pub struct StereoCore<const W: usize, const C: usize, const S: usize, const P: usize = 0> {
    config: Config,
    left: Linker<C, S>,
    right: Linker<C, S>,
    /// Scratch: the edge points of the row being linked. A row cannot
    /// link more than `C` edge points (each continues or starts a distinct
    /// chain), so `C` slots lose nothing that linking would keep.
    edges: [EdgePoint; C],
    /// Scratch: per right segment, the best score any left segment gives
    /// it (the uniqueness term; filled only when it is on).
    best: [f32; S],
    /// Scratch: the right segments by column, so each left segment is
    /// tested only against those whose disparity can be in range.
    columns: ColumnIndex<S>,
    /// Scratch: the neighbourhood support between the frame's mixtures
    /// (used only when `Thresholds::support` is on).
    support: Support<S>,
    /// Scratch: the candidates the uniqueness pass found, so the matching
    /// pass need not test the pairs again (`P` slots; none on the boards).
    cache: CandidateCache<P>,
    frame_id: u32,
    v: u32,
    state: State,
    counters: Counters,
}

impl<const W: usize, const C: usize, const S: usize, const P: usize> StereoCore<W, C, S, P> {
    const CHECK: () = assert!(W >= 3 && W <= MAX_WIDTH, "row width must be 3..=4096");

    /// A new core (cheap and `const`: usable in a `static`).
    pub const fn new(config: Config) -> Self {
        #[allow(clippy::let_unit_value)]
        let _ = Self::CHECK;
        Self {
            config,
            left: Linker::new(),
            right: Linker::new(),
            edges: [EdgePoint::EMPTY; C],
            best: [0.0; S],
            columns: ColumnIndex::new(),
            support: Support::new(),
            cache: CandidateCache::new(),
            frame_id: 0,
            v: 0,
            state: State::Idle,
            counters: Counters {
                rows: 0,
                rows_bad_length: 0,
                rows_refused: 0,
                left: LinkCounters::ZERO,
                right: LinkCounters::ZERO,
                candidates_dropped: 0,
                unmatched: 0,
                sink_errors: 0,
            },
        }
    }

    /// A core whose every byte is zero, with an all-zero configuration
    /// (every field listed: a new configuration field must be added here)
    /// (call [`set_config`](Self::set_config) before the first frame). A
    /// `static` of it goes to `.bss`, not `.data`: no 22 KiB flash image
    /// for the QVGA core and no copy at boot.
    pub const fn unconfigured() -> Self {
        Self::new(Config {
            rig: Rig {
                f: 0.0,
                cx: 0.0,
                cy: 0.0,
                baseline: 0.0,
                height: 0,
                mount_height: 0.0,
                sigma_e2: 0.0,
            },
            thresholds: Thresholds {
                t_g: 0,
                gap: 0,
                n_min: 0,
                c_max: 0.0,
                r_max: 0.0,
                d_min: 0.0,
                d_max: 0.0,
                rho_min: 0.0,
                dc_max: 0.0,
                sigma_c: 0.0,
                sigma_k: 0.0,
                k: 0,
                link_tol: 0.0,
                rho_shorter: false,
                merge_d: 0.0,
                t_g_right: 0,
                n_min_right: 0,
                r_max_right: 0.0,
                c_max_right: 0.0,
                gap_right: 0,
                sigma_i: 0.0,
                sigma_i_far: 0.0,
                uniqueness: 0.0,
                corr_var: 0.0,
                support: 0.0,
                support_radius: 0.0,
                support_gap: 0,
                support_dg: 0.0,
                support_iterations: 0,
                none: NoneModel {
                    w: [0.0; crate::matching::NONE_FEATURES],
                },
            },
        })
    }

    /// Row width, pixels.
    pub const WIDTH: usize = W;

    /// Current configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Replace the configuration (takes effect for the next row).
    pub fn set_config(&mut self, config: Config) {
        self.config = config;
    }

    /// Replace the thresholds only.
    pub fn set_thresholds(&mut self, thresholds: Thresholds) {
        self.config.thresholds = thresholds;
    }

    /// Open frame `frame_id`: forget the previous frame (in place).
    pub fn begin(&mut self, frame_id: u32) {
        self.left.reset();
        self.right.reset();
        self.frame_id = frame_id;
        self.v = 0;
        self.state = State::Open;
        self.counters = Counters::default();
    }

    /// Push the next row pair (top to bottom). Both rows must be `W` bytes.
    pub fn push_rows(&mut self, left: &[u8], right: &[u8]) -> Result<(), RowError> {
        if self.state != State::Open {
            self.counters.rows_refused = self.counters.rows_refused.saturating_add(1);
            return Err(RowError::NotStarted);
        }
        if left.len() != W || right.len() != W {
            self.counters.rows_bad_length = self.counters.rows_bad_length.saturating_add(1);
            return Err(RowError::WrongLength {
                left: left.len(),
                right: right.len(),
            });
        }
        if self.v as usize >= MAX_ROWS {
            self.counters.rows_refused = self.counters.rows_refused.saturating_add(1);
            return Err(RowError::TooManyRows);
        }
        let v = self.v as u16;
        let th = &self.config.thresholds;
        let se2 = self.config.rig.sigma_e2;
        let (n, dropped) = scan_row(left, th.t_g, &mut self.edges);
        let edges = self.edges.get(..n).unwrap_or(&[]);
        self.left.push_row(v, edges, th, se2, dropped);
        let th = &self.config.thresholds.for_right();
        let (n, dropped) = scan_row(right, th.t_g, &mut self.edges);
        let edges = self.edges.get(..n).unwrap_or(&[]);
        self.right.push_row(v, edges, th, se2, dropped);
        self.v += 1;
        self.counters.rows = self.counters.rows.saturating_add(1);
        Ok(())
    }

    /// Close the frame: finish all chains, match every left segment and
    /// hand one [`Mixture`] per left segment to `sink`, then report. A sink
    /// error is counted and the remaining mixtures are still offered.
    /// Calling `finish` without an open frame reports an empty frame.
    pub fn finish<M: MixtureSink>(&mut self, sink: &mut M) -> Summary {
        let th = self.config.thresholds;
        let se2 = self.config.rig.sigma_e2;
        if self.state == State::Open {
            self.left.flush(&th, se2);
            self.right.flush(&th.for_right(), se2);
        }
        self.state = State::Idle;
        let mut summary = Summary {
            frame_id: self.frame_id,
            segments_left: self.left.segments().len() as u16,
            segments_right: self.right.segments().len() as u16,
            ..Summary::default()
        };
        let rights = self.right.segments();
        self.columns.build(&self.config, W, rights);
        let support = Support::<S>::enabled(&self.config);
        if P == 0 && !support && self.config.thresholds.uniqueness > 0.0 {
            self.match_lent(sink, &mut summary);
            self.counters.left = self.left.counters();
            self.counters.right = self.right.counters();
            summary.counters = self.counters;
            return summary;
        }
        let rights = self.right.segments();
        let best: &[f32] = if self.config.thresholds.uniqueness > 0.0 {
            best_left_scores_kept(
                &self.config,
                self.left.segments(),
                rights,
                &mut self.columns,
                &mut self.best,
                &mut self.cache,
            );
            &self.best
        } else {
            self.cache.clear();
            &[]
        };
        // Every mixture is built here in turn (no copy of its hypotheses).
        let mut m = Mixture::EMPTY;
        if support {
            // First pass: every mixture, for the support between them.
            self.support.clear();
            // Each trace lets the second pass rebuild the mixture from the
            // few right segments that changed it (the same mixture).
            for (i, l) in self.left.segments().iter().enumerate() {
                self.support.begin_trace(i);
                let trace = &mut |ri| self.support.trace(ri);
                match_segment_kept_into(
                    &self.config,
                    i as u16,
                    l,
                    rights,
                    self.cache.take(i).map(|kept| kept.all()),
                    &mut self.columns,
                    best,
                    trace,
                    &mut m,
                );
                self.support.end_trace(&m);
                self.support.record(i, &m);
            }
            // The column index's entries hold the neighbours that do not
            // fit the support's pool; if they were needed, the index is
            // built again when a mixture of the second pass is not
            // replayed from its trace (else it stays empty until the next
            // frame).
            let lent = self.columns.lend();
            if self
                .support
                .relax_lent(&self.config, self.left.segments(), lent)
            {
                if self.support.traced_all() {
                    self.columns.clear();
                } else {
                    self.columns.build(&self.config, W, rights);
                }
            }
            // The second pass reads the kept candidates again.
            self.cache.rewind();
        }
        for (i, l) in self.left.segments().iter().enumerate() {
            let trace = if support {
                self.support.replay(i)
            } else {
                None
            };
            // The kept candidates: the only matching pass without the
            // support; with it, the second (a replay of the first's trace).
            let kept = self.cache.take(i);
            match (trace, kept) {
                (Some((candidates, changes)), Some(kept)) => {
                    let found = kept.only(changes);
                    match_segment_found_into(
                        &self.config,
                        i as u16,
                        l,
                        rights,
                        found,
                        best,
                        &mut |_| {},
                        &mut m,
                    );
                    m.candidates = candidates;
                }
                (Some((candidates, changes)), None) => match_segment_replay_into(
                    &self.config,
                    i as u16,
                    l,
                    rights,
                    best,
                    changes,
                    candidates,
                    &mut m,
                ),
                (None, kept) => match_segment_kept_into(
                    &self.config,
                    i as u16,
                    l,
                    rights,
                    kept.map(|kept| kept.all()),
                    &mut self.columns,
                    best,
                    &mut |_| {},
                    &mut m,
                ),
            }
            if support {
                self.support.apply(i, &mut m);
            }
            emit(
                &self.config.thresholds,
                &mut self.counters,
                &mut summary,
                sink,
                &mut m,
            );
        }
        self.counters.left = self.left.counters();
        self.counters.right = self.right.counters();
        summary.counters = self.counters;
        summary
    }

    /// [`finish`](Self::finish)'s matching with the uniqueness term and
    /// without the support or a [`CandidateCache`] (the boards' way with
    /// [`Thresholds::REAL_CAMERA_BOARD`]): the uniqueness pass keeps each
    /// candidate's right index and score in the support's memory
    /// ([`Support::lend`]), and the matching pass rebuilds the candidates
    /// from them ([`Candidate::rebuild`]) instead of testing the pairs
    /// again (the left segments that did not fit are matched over their
    /// window). The same mixtures.
    fn match_lent<M: MixtureSink>(&mut self, sink: &mut M, summary: &mut Summary) {
        let lefts = self.left.segments();
        let rights = self.right.segments();
        let mut lent = self.support.lend();
        best_left_scores_lent(
            &self.config,
            lefts,
            rights,
            &mut self.columns,
            &mut self.best,
            &mut lent,
        );
        let best = &self.best;
        let mut m = Mixture::EMPTY;
        for (i, l) in lefts.iter().enumerate() {
            let kept = lent.take(i).map(|kept| {
                kept.filter_map(|(ri, score)| {
                    Some((ri, Candidate::rebuild(l, rights.get(ri)?, score)?))
                })
            });
            match_segment_kept_into(
                &self.config,
                i as u16,
                l,
                rights,
                kept,
                &mut self.columns,
                best,
                &mut |_| {},
                &mut m,
            );
            emit(
                &self.config.thresholds,
                &mut self.counters,
                summary,
                sink,
                &mut m,
            );
        }
    }

    /// Left segments of the current (or last finished) frame.
    pub fn left_segments(&self) -> &[Segment] {
        self.left.segments()
    }

    /// Right segments of the current (or last finished) frame.
    pub fn right_segments(&self) -> &[Segment] {
        self.right.segments()
    }

    /// Counters so far in the current frame.
    pub fn counters(&self) -> Counters {
        let mut c = self.counters;
        c.left = self.left.counters();
        c.right = self.right.counters();
        c
    }

    /// Rows pushed into the current frame.
    pub fn rows(&self) -> u32 {
        self.v
    }
}
