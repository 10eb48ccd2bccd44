//! `glance replay FILE.mcap`: the recorded frames decoded again by the
//! link's own [`Receiver`], the observations assembled again from them,
//! fused again with the recorded poses into a fresh map, and planned again
//! with the recorded prior map, rig and planner options; each result is
//! compared with what the live run recorded.
//!
//! Equal means bit for bit: the JSON of both (every `f64` printed in its
//! shortest round-trip form, parsed back exactly) is the same text, except
//! the planner's wall-clock time (`stats.wall_ms`) and the link's counts
//! in an observation (the retries of a live link are not replayed; the
//! decoding counts are compared frame by frame instead). A plan the live
//! budget stopped (`proven_optimal: false`) is counted as not comparable:
//! replay plans without a budget.
//!
//! A damaged file (truncated, or a chunk whose CRC or compression is
//! broken) ends the replay where the damage starts; everything before it
//! is replayed and compared, and the report says where and why it stopped.

use std::collections::HashMap;

use base64::Engine;
use mcap::read::Options;
use serde::Serialize;

use glance_link::daemon::brain::Brain;
use glance_link::link::WireObservation;
use glance_link::receiver::{decoding_counts, Received, Receiver};
use glance_link::wire::observation;
use glance_link::LinkStats;
use glance_model::geometry::Pose;
use glance_protocol::{BoardMessage, ErrorCode, Mixture, PROTOCOL_VERSION};

use crate::recorder::{observation_record, plan_record};
use crate::topics::{self, PlanRecord, SessionRecord, WireRecord};

/// Most differences listed in a report.
const MAX_LISTED: usize = 8;

/// Options of a replay.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReplayOptions {
    /// Stop at this many seconds after the recording's first message.
    pub until: Option<f64>,
}

/// Why a recording cannot be replayed at all.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// Not an MCAP file (or not even its header is readable).
    #[error("not a readable MCAP file: {0}")]
    NotMcap(String),
    /// Recorded with another protocol version.
    #[error("the recording speaks glance protocol version {recorded}, this glance speaks version {current}: replay it with the glance that recorded it")]
    Version {
        /// The recording's (its handshake's).
        recorded: u16,
        /// This build's [`PROTOCOL_VERSION`].
        current: u16,
    },
}

/// What a replay found.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ReplayReport {
    /// The recording's protocol version (from its session).
    pub protocol_version: Option<u16>,
    /// Messages read.
    pub messages: u64,
    /// Seconds from the first to the last message replayed.
    pub seconds: f64,
    /// Frames decoded again.
    pub frames: u64,
    /// Frames after which the decoding counts differ from the recorded ones.
    pub frames_differ: u64,
    /// Observations assembled again and compared.
    pub observations: u64,
    /// Of them, equal to the recorded ones.
    pub observations_equal: u64,
    /// Planning steps compared.
    pub plans: u64,
    /// Of them, equal bit for bit.
    pub plans_equal: u64,
    /// Plans the live budget stopped (not comparable).
    pub plans_not_comparable: u64,
    /// The first differences, described.
    pub differences: Vec<String>,
    /// Where and why the file's readable part ends (damaged files).
    pub damage: Option<String>,
    /// Stopped at `--until`.
    pub stopped_at_until: bool,
    /// Everything compared was equal.
    pub identical: bool,
}

impl ReplayReport {
    fn differ(&mut self, what: String) {
        if self.differences.len() < MAX_LISTED {
            self.differences.push(what);
        }
    }

    /// One line per finding, for people.
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "replayed {} messages ({:.2} s): {} frames decoded again ({} with other counts), {} of {} observations equal, {} of {} plans equal bit for bit",
            self.messages,
            self.seconds,
            self.frames,
            self.frames_differ,
            self.observations_equal,
            self.observations,
            self.plans_equal,
            self.plans,
        );
        if self.plans_not_comparable > 0 {
            s += &format!(
                " ({} stopped by the live budget, not comparable)",
                self.plans_not_comparable
            );
        }
        if self.stopped_at_until {
            s += "; stopped at --until";
        }
        for d in &self.differences {
            s += &format!("\ndiffers: {d}");
        }
        if let Some(d) = &self.damage {
            s += &format!("\ndamaged: {d}");
        }
        s += if self.identical {
            "\nidentical: every plan equals the recorded one"
        } else {
            "\nNOT identical"
        };
        s
    }
}

/// An observation assembled from the frames, as the link assembles it
/// (`ObservationBegin`, its mixtures in increasing segment order, the
/// `ObservationEnd` of the same capture).
#[derive(Default)]
struct Assembler {
    current: Option<(u16, u32, Vec<Mixture>)>,
    done: HashMap<u16, WireObservation>,
}

impl Assembler {
    fn feed(&mut self, r: Received) {
        match r {
            Received::Message(BoardMessage::ObservationBegin(b)) => {
                self.current = Some((b.seq, b.frame_id, Vec::new()));
            }
            Received::Message(BoardMessage::Mixture(m)) => {
                if let Some((_, _, ms)) = &mut self.current {
                    if ms
                        .last()
                        .is_some_and(|l| l.segment_index >= m.segment_index)
                    {
                        self.current = None;
                    } else {
                        ms.push(m);
                    }
                }
            }
            Received::Message(BoardMessage::ObservationEnd(e)) => {
                if let Some((seq, frame_id, mixtures)) = self.current.take() {
                    if seq == e.seq {
                        self.done
                            .insert(seq, WireObservation::ended(frame_id, mixtures, &e));
                    }
                }
            }
            Received::Message(BoardMessage::Hello(_)) | Received::Restarted => self.current = None,
            Received::Message(BoardMessage::Error(e)) if e.code == ErrorCode::BUSY => {
                self.current = None
            }
            _ => {}
        }
    }
}

/// Remove `stats.wall_ms` of a plan record's plan (the one field the
/// clock sets).
fn without_clock(mut v: serde_json::Value) -> serde_json::Value {
    if let Some(s) = v
        .get_mut("plan")
        .and_then(|p| p.get_mut("stats"))
        .and_then(|s| s.as_object_mut())
    {
        s.remove("wall_ms");
    }
    v
}

/// Equal as JSON text: every number printed in its shortest round-trip
/// form, so equal text is equal bits (`-0.0` and `0.0` differ).
fn same_text(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    serde_json::to_string(a).ok() == serde_json::to_string(b).ok()
}

/// The replay's state between messages.
struct Replayer {
    report: ReplayReport,
    receiver: Receiver,
    stats: LinkStats,
    assembler: Assembler,
    session: Option<SessionRecord>,
    brain: Option<Brain>,
    /// The replay's plan of the last observation, waiting for the record.
    pending_plan: Option<PlanRecord>,
}

impl Replayer {
    fn session(&mut self, data: &[u8]) -> Result<(), ReplayError> {
        let s: SessionRecord = match serde_json::from_slice(data) {
            Ok(s) => s,
            Err(e) => {
                self.report
                    .differ(format!("{}: unreadable: {e}", topics::SESSION));
                return Ok(());
            }
        };
        if s.protocol_version != PROTOCOL_VERSION {
            return Err(ReplayError::Version {
                recorded: s.protocol_version,
                current: PROTOCOL_VERSION,
            });
        }
        self.report.protocol_version = Some(s.protocol_version);
        if self.brain.is_none() {
            if let Some(prior) = &s.prior {
                let mut b = Brain::new(prior.clone(), s.rig);
                b.options = s.planner.options();
                self.brain = Some(b);
            }
        }
        if self.session.is_none() {
            self.session = Some(s);
        }
        Ok(())
    }

    fn wire(&mut self, data: &[u8]) {
        let rec: WireRecord = match serde_json::from_slice(data) {
            Ok(r) => r,
            Err(e) => {
                return self
                    .report
                    .differ(format!("{}: unreadable: {e}", topics::WIRE))
            }
        };
        let bytes = match base64::engine::general_purpose::STANDARD.decode(&rec.bytes) {
            Ok(b) => b,
            Err(e) => {
                return self
                    .report
                    .differ(format!("{}: bad base64: {e}", topics::WIRE))
            }
        };
        let mut received = Vec::new();
        self.receiver.push(&bytes, &mut self.stats, &mut received);
        for r in received {
            self.assembler.feed(r);
        }
        if rec.cut {
            self.receiver.reset(&mut self.stats);
        }
        self.report.frames += 1;
        let (ours, theirs) = (decoding_counts(&self.stats), decoding_counts(&rec.link));
        if ours != theirs {
            self.report.frames_differ += 1;
            let which: Vec<String> = ours
                .iter()
                .zip(&theirs)
                .filter(|(a, b)| a.1 != b.1)
                .map(|(a, b)| format!("{} {} (recorded {})", a.0, a.1, b.1))
                .collect();
            let n = self.report.frames;
            self.report
                .differ(format!("frame {n}: decoding counts {}", which.join(", ")));
        }
    }

    fn observation(&mut self, data: &[u8]) {
        let recorded: serde_json::Value = match serde_json::from_slice(data) {
            Ok(v) => v,
            Err(e) => {
                return self
                    .report
                    .differ(format!("{}: unreadable: {e}", topics::OBSERVATION))
            }
        };
        let seq = recorded["seq"].as_u64().and_then(|s| u16::try_from(s).ok());
        let pose: Option<Pose> = serde_json::from_value(recorded["pose"].clone()).ok();
        let (Some(seq), Some(pose)) = (seq, pose) else {
            return self
                .report
                .differ(format!("{}: no seq or pose", topics::OBSERVATION));
        };
        self.report.observations += 1;
        let Some(mut obs) = self.assembler.done.remove(&seq) else {
            return self
                .report
                .differ(format!("observation {seq}: not in the recorded frames"));
        };
        obs.attempts = recorded["attempts"]
            .as_u64()
            .and_then(|a| u32::try_from(a).ok())
            .unwrap_or(1);
        let mut ours = observation_record(&obs, &pose, &LinkStats::default());
        ours["link"] = recorded["link"].clone();
        if same_text(&ours, &recorded) {
            self.report.observations_equal += 1;
        } else {
            self.report.differ(format!(
                "observation {seq}: mixtures differ from the recorded ones"
            ));
        }
        if let Some(b) = self.brain.as_mut() {
            b.fuse(&observation(pose, &obs));
            self.pending_plan = Some(plan_record(seq, &pose, &b.plan(&pose)));
        }
    }

    fn plan(&mut self, data: &[u8]) {
        let recorded: serde_json::Value = match serde_json::from_slice(data) {
            Ok(v) => v,
            Err(e) => {
                return self
                    .report
                    .differ(format!("{}: unreadable: {e}", topics::PLAN))
            }
        };
        self.report.plans += 1;
        let seq = recorded["seq"].as_u64().unwrap_or(u64::MAX);
        if recorded["plan"]["proven_optimal"] == serde_json::Value::Bool(false) {
            self.report.plans_not_comparable += 1;
            self.pending_plan = None;
            return;
        }
        let Some(ours) = self.pending_plan.take() else {
            return self.report.differ(format!(
                "plan after observation {seq}: not made again (no prior map or observation)"
            ));
        };
        let ours = serde_json::to_value(&ours).unwrap_or_default();
        if same_text(&without_clock(ours), &without_clock(recorded)) {
            self.report.plans_equal += 1;
        } else {
            self.report.differ(format!(
                "plan after observation {seq}: differs from the recorded one"
            ));
        }
    }
}

/// A channel declaration (`Some(topic)`) or a message: channel id, log
/// time (Unix ns), data.
type Item = (u16, Option<String>, u64, Vec<u8>);

/// The channels and messages of one top-level record, a chunk's only
/// after its contents were checked: decompressed to its stated size, and
/// its CRC (when it has one) equal to that of the decompressed bytes.
fn chunk_records(record: mcap::records::Record<'_>) -> Result<Vec<Item>, String> {
    use mcap::records::Record;
    match record {
        Record::Channel(c) => Ok(vec![(c.id, Some(c.topic), 0, Vec::new())]),
        Record::Message { header, data } => Ok(vec![(
            header.channel_id,
            None,
            header.log_time,
            data.into_owned(),
        )]),
        Record::Chunk { header, data } => {
            let raw = match header.compression.as_str() {
                "" => data.to_vec(),
                "zstd" => zstd::bulk::decompress(&data, header.uncompressed_size as usize)
                    .map_err(|e| format!("a chunk does not decompress ({e})"))?,
                other => {
                    return Err(format!(
                        "a chunk compressed with {other:?}, which replay does not read"
                    ))
                }
            };
            if raw.len() as u64 != header.uncompressed_size {
                return Err(format!(
                    "a chunk of {} bytes where its header says {}",
                    raw.len(),
                    header.uncompressed_size
                ));
            }
            let crc = crc32fast::hash(&raw);
            if header.uncompressed_crc != 0 && crc != header.uncompressed_crc {
                return Err(format!(
                    "chunk CRC failed (expected {:08X}, got {crc:08X})",
                    header.uncompressed_crc
                ));
            }
            let mut out = Vec::new();
            for rec in mcap::read::ChunkReader::new(header, &data).map_err(|e| e.to_string())? {
                out.extend(chunk_records(rec.map_err(|e| e.to_string())?)?);
            }
            Ok(out)
        }
        _ => Ok(Vec::new()),
    }
}

/// Replay the MCAP file `bytes` (the whole file, or what is left of it).
pub fn replay(bytes: &[u8], options: &ReplayOptions) -> Result<ReplayReport, ReplayError> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(ReplayError::NotMcap(format!(
            "it does not start with the MCAP magic ({} bytes)",
            bytes.len()
        )));
    }
    let records = mcap::read::LinearReader::new_with_options(bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| ReplayError::NotMcap(e.to_string()))?;
    let mut r = Replayer {
        report: ReplayReport::default(),
        receiver: Receiver::new(),
        stats: LinkStats::default(),
        assembler: Assembler::default(),
        session: None,
        brain: None,
        pending_plan: None,
    };
    let mut topics: HashMap<u16, String> = HashMap::new();
    let mut first: Option<u64> = None;
    'file: for record in records {
        // A chunk is checked whole (decompressed, its CRC) before any of
        // its messages is replayed: damage never reaches the replay.
        let messages = match record.map_err(|e| e.to_string()).and_then(chunk_records) {
            Ok(m) => m,
            Err(e) => {
                r.report.damage = Some(format!(
                    "{e} after {} readable messages; the messages before it were replayed",
                    r.report.messages
                ));
                break;
            }
        };
        for (channel_id, topic, log_time, data) in messages {
            if let Some(t) = topic {
                topics.insert(channel_id, t);
                continue;
            }
            let t0 = *first.get_or_insert(log_time);
            let t = log_time.saturating_sub(t0) as f64 * 1e-9;
            if options.until.is_some_and(|u| t > u) {
                r.report.stopped_at_until = true;
                break 'file;
            }
            r.report.messages += 1;
            r.report.seconds = t;
            match topics.get(&channel_id).map(String::as_str) {
                Some(topics::SESSION) => r.session(&data)?,
                Some(topics::WIRE) => r.wire(&data),
                Some(topics::OBSERVATION) => r.observation(&data),
                Some(topics::PLAN) => r.plan(&data),
                Some(_) => {}
                None => r
                    .report
                    .differ(format!("a message on unknown channel {channel_id}")),
            }
        }
    }
    let rep = &mut r.report;
    if rep.damage.is_none() && !rep.stopped_at_until && !bytes.ends_with(mcap::MAGIC) {
        rep.damage = Some(format!(
            "the file ends after {} readable messages, before its summary and closing magic (truncated)",
            rep.messages
        ));
    }
    if rep.messages == 0 && rep.damage.is_none() {
        rep.differ("the recording has no messages".into());
    }
    rep.identical = rep.differences.is_empty()
        && rep.frames_differ == 0
        && rep.observations_equal == rep.observations
        && rep.plans_equal + rep.plans_not_comparable == rep.plans;
    Ok(r.report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_is_not_an_mcap_file() {
        let e = replay(b"not an mcap file at all", &ReplayOptions::default()).unwrap_err();
        assert!(matches!(e, ReplayError::NotMcap(_)), "{e}");
        assert!(e.to_string().contains("MCAP"));
    }

    #[test]
    fn only_the_clock_is_ignored() {
        let a = serde_json::json!({"plan": {"expected_cost": 1.5, "stats": {"wall_ms": 3.0, "memo_hits": 2}}});
        let b = serde_json::json!({"plan": {"expected_cost": 1.5, "stats": {"wall_ms": 9.0, "memo_hits": 2}}});
        assert_eq!(without_clock(a.clone()), without_clock(b));
        let c = serde_json::json!({"plan": {"expected_cost": 1.5000000000000002, "stats": {"wall_ms": 3.0, "memo_hits": 2}}});
        assert!(!same_text(&without_clock(a), &without_clock(c)));
    }
}
