//! The planning daemon: talks to a board over the [`crate::link`], takes the
//! robot pose from a [`PoseSource`], turns every observation into world-frame
//! mixtures, and reports everything as one JSON object per line
//! ([`Event`], schema in `docs/daemon.md`) on its event stream (stdout for
//! `glance daemon`); human-readable logs go to stderr.
//!
//! Nothing received is dropped without being counted: the link's
//! [`LinkStats`] travel with every observation event and in the final
//! `shutdown` event.

pub mod brain;

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_protocol::{Counters, Hello};
use serde::Serialize;

use crate::defmt_log::DefmtLog;
use crate::record::{NoRecorder, Recorder, Session};
use crate::wire::{rig_from_params, world_hypotheses};
use crate::{Link, LinkConfig, LinkError, LinkStats, WireObservation};

/// Where the robot is: odometry on a real robot, the simulator in the demo.
pub trait PoseSource {
    /// The robot pose now (world frame).
    fn pose(&mut self) -> Pose;
}

/// A robot that does not move (a fixed rig on a bench).
#[derive(Clone, Copy, Debug)]
pub struct FixedPose(pub Pose);

impl PoseSource for FixedPose {
    fn pose(&mut self) -> Pose {
        self.0
    }
}

/// A pose source from a closure (e.g. reading the simulated robot).
pub struct PoseFn<F>(pub F);

impl<F: FnMut() -> Pose> PoseSource for PoseFn<F> {
    fn pose(&mut self) -> Pose {
        (self.0)()
    }
}

/// One hypothesis in an event: weight, world-frame mean (m) and covariance
/// (m²).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HypothesisJson {
    /// Probability of this match.
    pub weight: f64,
    /// Mean `[x, y]`, metres, world frame.
    pub mean: [f64; 2],
    /// Covariance `[[xx, xy], [xy, yy]]`, m², world frame.
    pub cov: [[f64; 2]; 2],
}

/// One observed mixture in an event.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MixtureJson {
    /// Index of the left segment in its observation.
    pub segment: u16,
    /// Column of the segment at its mean row, pixels.
    pub column: f32,
    /// Rows `[top, bottom]`.
    pub rows: [u16; 2],
    /// The hypotheses, best first.
    pub hypotheses: Vec<HypothesisJson>,
    /// The board's probability that none of the hypotheses is the true
    /// match (protocol version 4; 0 with the firmware's default model).
    pub p_none: f64,
    /// [`mixture_digest`] of the wire mixture: which mixture the board
    /// sent this is (the soak checks every accepted one against the board's).
    pub digest: u64,
}

/// A 64-bit digest of a wire mixture (FNV-1a of its frame with sequence
/// number 0): equal for equal mixtures, every field included.
pub fn mixture_digest(m: &glance_protocol::Mixture) -> u64 {
    let bytes =
        glance_protocol::encode_frame_vec(0, &glance_protocol::BoardMessage::Mixture(m.clone()))
            .unwrap_or_default();
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The events of the daemon, one JSON object per line, tagged by `event`.
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
#[non_exhaustive]
pub enum Event {
    /// The board answered the handshake.
    Handshake {
        /// Board name.
        board: String,
        /// Its protocol version.
        protocol_version: u16,
        /// Its firmware version `major.minor.patch`.
        firmware: String,
        /// Its rig.
        rig: Rig,
    },
    /// An observation arrived.
    Observation {
        /// Capture sequence number.
        seq: u16,
        /// Camera frame number.
        frame_id: u32,
        /// Robot pose at capture.
        pose: Pose,
        /// Mixtures received.
        mixtures: usize,
        /// Hypotheses received.
        hypotheses: usize,
        /// Mixtures the board sent that did not arrive.
        missing: u16,
        /// Capture attempts it took.
        attempts: u32,
        /// What the firmware dropped or rejected.
        counters: CountersJson,
        /// The mixtures in the world frame (only with `--mixtures`).
        #[serde(skip_serializing_if = "Option::is_none")]
        detail: Option<Vec<MixtureJson>>,
        /// The link's counts so far.
        link: LinkStats,
    },
    /// Something worth knowing (reconnects, retries, plans not possible).
    Status {
        /// What happened.
        message: String,
    },
    /// A failure; `fatal` ones end the daemon.
    Error {
        /// What went wrong.
        message: String,
        /// Whether the daemon stops.
        fatal: bool,
    },
    /// A plan (the planner's JSON as `plan`).
    Plan {
        /// Robot pose the plan starts from.
        pose: Pose,
        /// The plan.
        plan: serde_json::Value,
    },
    /// The daemon stops.
    Shutdown {
        /// Why.
        reason: String,
        /// Observations made.
        observations: u64,
        /// The link's final counts.
        link: LinkStats,
    },
}

/// The firmware counters in an event.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CountersJson {
    /// Row pairs processed.
    pub rows: u32,
    /// Segments in the left / right image.
    pub segments: [u32; 2],
    /// Left segments with no candidate.
    pub unmatched: u32,
    /// Capacity overflows (edge points, chains, segments dropped).
    pub overflows: u32,
    /// Hypotheses or mixtures that could not be encoded or sent.
    pub unsent: u32,
}

impl From<&Counters> for CountersJson {
    fn from(c: &Counters) -> Self {
        Self {
            rows: c.rows,
            segments: [c.segments_left, c.segments_right],
            unmatched: c.unmatched,
            overflows: c
                .edge_points_dropped
                .saturating_add(c.chains_dropped)
                .saturating_add(c.segments_dropped),
            unsent: c.hypotheses_unencodable.saturating_add(c.mixtures_unsent),
        }
    }
}

/// The handshake event of a `Hello`.
pub fn handshake_event(h: &Hello) -> Event {
    Event::Handshake {
        board: h.board.as_str().to_string(),
        protocol_version: h.protocol_version,
        firmware: format!(
            "{}.{}.{}",
            h.firmware.major, h.firmware.minor, h.firmware.patch
        ),
        rig: rig_from_params(&h.rig),
    }
}

/// The observation event of an observation seen from `pose`.
pub fn observation_event(
    obs: &WireObservation,
    pose: &Pose,
    link: &LinkStats,
    detail: bool,
) -> Event {
    Event::Observation {
        seq: obs.seq,
        frame_id: obs.frame_id,
        pose: *pose,
        mixtures: obs.mixtures.len(),
        hypotheses: obs.mixtures.iter().map(|m| m.hypotheses.len()).sum(),
        missing: obs.missing,
        attempts: obs.attempts,
        counters: (&obs.counters).into(),
        detail: detail.then(|| {
            obs.mixtures
                .iter()
                .map(|m| MixtureJson {
                    segment: m.segment_index,
                    column: m.segment.a(),
                    rows: [m.segment.v_top, m.segment.v_bot],
                    hypotheses: world_hypotheses(pose, m)
                        .into_iter()
                        .map(|(weight, g)| HypothesisJson {
                            weight,
                            mean: [g.mean.x, g.mean.y],
                            cov: [
                                [g.cov[(0, 0)], g.cov[(0, 1)]],
                                [g.cov[(1, 0)], g.cov[(1, 1)]],
                            ],
                        })
                        .collect(),
                    p_none: crate::wire::observed_p_none(m),
                    digest: mixture_digest(m),
                })
                .collect()
        }),
        link: link.clone(),
    }
}

/// Writes events as JSON lines and flushes each one (and hands each to a
/// [`Recorder`], when one is set).
pub struct EventWriter<W: Write> {
    out: W,
    recorder: Option<Arc<dyn Recorder>>,
}

impl<W: Write> EventWriter<W> {
    /// Events to `out`.
    pub fn new(out: W) -> Self {
        Self {
            out,
            recorder: None,
        }
    }

    /// Hand every event to `recorder` too (as its JSON line).
    pub fn set_recorder(&mut self, recorder: Arc<dyn Recorder>) {
        self.recorder = Some(recorder);
    }

    /// Write one event as one line.
    pub fn emit(&mut self, e: &Event) -> std::io::Result<()> {
        let line = serde_json::to_string(e).map_err(std::io::Error::other)?;
        if let Some(r) = &self.recorder {
            let level = match e {
                Event::Error { fatal: true, .. } => 4,
                Event::Error { .. } => 3,
                _ => 2,
            };
            r.event(level, &line);
        }
        writeln!(self.out, "{line}")?;
        self.out.flush()
    }
}

/// Settings of `glance daemon`.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct DaemonConfig {
    /// The link.
    pub link: LinkConfig,
    /// Pause between captures.
    pub interval: Duration,
    /// Stop after this many observations (`None`: until Ctrl-C).
    pub max_observations: Option<u64>,
    /// Put the world-frame mixtures into observation events.
    pub detail: bool,
    /// The prior map to fuse and plan with (`None`: observations only).
    pub prior: Option<brain::PriorMap>,
    /// Board ELF whose defmt table decodes the board's `Log` frames
    /// (printed on stderr; `None`: they are counted undecodable).
    pub elf: Option<std::path::PathBuf>,
    /// The image size `(width, height)` the rig's calibration is for: a
    /// board whose `Hello` reports another is refused.
    pub image_size: Option<(u32, u32)>,
}

impl DaemonConfig {
    /// Observations every 0.5 s over `link` until stopped, without detail,
    /// prior map or ELF.
    pub fn new(link: LinkConfig) -> Self {
        Self {
            link,
            interval: Duration::from_millis(500),
            max_observations: None,
            detail: false,
            prior: None,
            elf: None,
            image_size: None,
        }
    }
}

/// Report `message` as a fatal error event and return it as the daemon's
/// error (a failing event stream is named in it too).
fn fatal<W: Write>(events: &mut EventWriter<W>, message: String) -> String {
    match events.emit(&Event::Error {
        message: message.clone(),
        fatal: true,
    }) {
        Ok(()) => message,
        Err(e) => format!("{message} (event stream: {e})"),
    }
}

/// Run the daemon until `stop` is set or `max_observations` are made.
/// Returns the number of observations; a version mismatch is an error (it
/// cannot heal), a lost board is retried forever with backoff.
pub fn run<W: Write>(
    config: &DaemonConfig,
    pose: &mut dyn PoseSource,
    events: &mut EventWriter<W>,
    stop: Arc<AtomicBool>,
) -> Result<u64, String> {
    run_recorded(config, pose, events, stop, Arc::new(NoRecorder))
}

/// [`run`], telling `recorder` every frame received, the session, each
/// observation, map and plan, the board's log and the events
/// ([`crate::record`]).
pub fn run_recorded<W: Write>(
    config: &DaemonConfig,
    pose: &mut dyn PoseSource,
    events: &mut EventWriter<W>,
    stop: Arc<AtomicBool>,
    recorder: Arc<dyn Recorder>,
) -> Result<u64, String> {
    events.set_recorder(recorder.clone());
    let io = |e: std::io::Error| format!("event stream: {e}");
    let mut observations = 0u64;
    let mut backoff = config.link.backoff_initial;
    let mut link_stats = LinkStats::default();
    let mut brain: Option<brain::Brain> = None;
    let elf = match &config.elf {
        Some(p) => {
            // Read and checked once; a bad ELF is a configuration error.
            let bytes = std::fs::read(p).map_err(|e| format!("--elf {}: {e}", p.display()))?;
            DefmtLog::from_elf_bytes(&bytes).map_err(|e| format!("--elf {}: {e}", p.display()))?;
            Some(bytes)
        }
        None => None,
    };
    'connect: while !stop.load(Ordering::Relaxed) {
        let mut link = match Link::open_recorded(config.link.clone(), Some(recorder.clone())) {
            Ok(l) => l,
            Err(LinkError::Interrupted) => break,
            // Retrying cannot help: report once and stop.
            Err(e @ (LinkError::Version(_) | LinkError::Configure(_))) => {
                let message = match e {
                    LinkError::Version(v) => {
                        format!("{v}; update the board's firmware or the host")
                    }
                    e => e.to_string(),
                };
                return Err(fatal(events, message));
            }
            Err(e) => {
                events
                    .emit(&Event::Status {
                        message: format!("board not reachable: {e}; retrying in {backoff:?}"),
                    })
                    .map_err(io)?;
                sleep_unless(&stop, backoff);
                backoff = (backoff * 2).min(config.link.backoff_max);
                continue;
            }
        };
        backoff = config.link.backoff_initial;
        link.set_stop_flag(stop.clone());
        if let Some(bytes) = &elf {
            if let Ok(d) = DefmtLog::from_elf_bytes(bytes) {
                link.set_defmt(d);
            }
        }
        if let Some(h) = link.hello() {
            events.emit(&handshake_event(h)).map_err(io)?;
            if let Some((w, ht)) = config.image_size {
                if (u32::from(h.rig.width), u32::from(h.rig.height)) != (w, ht) {
                    return Err(fatal(
                        events,
                        format!(
                            "the calibration is for {w}×{ht} images, the board's cameras deliver {}×{}",
                            h.rig.width, h.rig.height
                        ),
                    ));
                }
            }
            if let (None, Some(prior)) = (&brain, &config.prior) {
                brain = Some(brain::Brain::new(prior.clone(), rig_from_params(&h.rig)));
            }
            let rig = brain
                .as_ref()
                .map_or_else(|| rig_from_params(&h.rig), |b| b.rig);
            let options = brain.as_ref().map(|b| b.options).unwrap_or_default();
            recorder.session(&Session {
                hello: h,
                rig: &rig,
                prior: brain.as_ref().map(|b| &b.prior),
                options: &options,
            });
        }
        loop {
            if stop.load(Ordering::Relaxed) {
                link_stats = link.stats().clone();
                break 'connect;
            }
            if config.max_observations.is_some_and(|m| observations >= m) {
                link_stats = link.stats().clone();
                break 'connect;
            }
            let p = pose.pose();
            recorder.pose(&p);
            match link.capture() {
                Ok(obs) => {
                    observations += 1;
                    recorder.observation(&obs, &p, link.stats());
                    events
                        .emit(&observation_event(&obs, &p, link.stats(), config.detail))
                        .map_err(io)?;
                    if let Some(b) = brain.as_mut() {
                        b.fuse(&crate::wire::observation(p, &obs));
                        recorder.map(obs.seq, &b.map);
                        let outcome = b.plan(&p);
                        recorder.plan(obs.seq, &p, &outcome);
                        match outcome {
                            Ok((_, plan, _)) => {
                                let v = serde_json::to_value(&plan)
                                    .unwrap_or_else(|e| serde_json::Value::String(e.to_string()));
                                events.emit(&Event::Plan { pose: p, plan: v }).map_err(io)?;
                            }
                            Err(brain::NoPlan::NoGapSeen) => events
                                .emit(&Event::Status {
                                    message: "no gap of the prior map seen yet: only the detour is known passable".into(),
                                })
                                .map_err(io)?,
                            Err(brain::NoPlan::Problem(e)) => events
                                .emit(&Event::Error {
                                    message: format!("planning problem refused: {e}"),
                                    fatal: false,
                                })
                                .map_err(io)?,
                        }
                    }
                }
                Err(LinkError::Interrupted) => {
                    link_stats = link.stats().clone();
                    break 'connect;
                }
                Err(LinkError::Version(v)) => {
                    return Err(fatal(
                        events,
                        format!("{v}; the board changed its protocol"),
                    ));
                }
                Err(e) => {
                    events
                        .emit(&Event::Error {
                            message: format!("{e}; reconnecting"),
                            fatal: false,
                        })
                        .map_err(io)?;
                    link_stats = link.stats().clone();
                    continue 'connect;
                }
            }
            sleep_unless(&stop, config.interval);
        }
    }
    let reason = if stop.load(Ordering::Relaxed) {
        "interrupted"
    } else {
        "done"
    };
    events
        .emit(&Event::Shutdown {
            reason: reason.into(),
            observations,
            link: link_stats,
        })
        .map_err(io)?;
    Ok(observations)
}

fn sleep_unless(stop: &AtomicBool, d: Duration) {
    let step = Duration::from_millis(20);
    let mut waited = Duration::ZERO;
    while waited < d && !stop.load(Ordering::Relaxed) {
        std::thread::sleep(step.min(d - waited));
        waited += step;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_are_single_json_lines() {
        let mut buf = Vec::new();
        let mut w = EventWriter::new(&mut buf);
        w.emit(&Event::Status {
            message: "a\nb".into(),
        })
        .unwrap();
        w.emit(&Event::Shutdown {
            reason: "done".into(),
            observations: 2,
            link: LinkStats::default(),
        })
        .unwrap();
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        let v: serde_json::Value = serde_json::from_str(lines[1]).unwrap();
        assert_eq!(v["event"], "shutdown");
        assert_eq!(v["link"]["frames_bad"], 0);
    }
}
