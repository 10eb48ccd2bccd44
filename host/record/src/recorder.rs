//! [`FoxgloveRecorder`]: the [`Recorder`] of `--record FILE.mcap` and
//! `--live ADDR`, one Foxglove SDK context whose channels
//! ([`crate::topics`]) go to an MCAP file, a WebSocket server, or both.
//! Each message's log time is the wall clock when the run reported it.
//!
//! The run's thread only copies what it reports into the writer's queue;
//! serialising, compressing and writing happen on the writer thread
//! ([`crate::writer`]).

use std::fs::File;
use std::io::BufWriter;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{SystemTime, UNIX_EPOCH};

use foxglove::messages::{FrameTransforms, Log, RawImage, SceneUpdate};
use foxglove::{
    Channel, Context, McapCompression, McapWriteOptions, McapWriterHandle, RawChannel, Schema,
    WebSocketServerHandle,
};

use glance_link::daemon::brain::NoPlan;
use glance_link::daemon::observation_event;
use glance_link::link::WireObservation;
use glance_link::record::{PlanOutcome, Recorder, Session, WireFrame};
use glance_link::LinkStats;
use glance_model::fusion::WorldMap;
use glance_model::geometry::Pose;
use glance_planner::Plan;

use crate::topics::{self, PlanRecord, PlannerRecord, SessionRecord};
use crate::writer::{self, Msg, PlanMsg, Shared, WriterStats};

/// Uncompressed bytes per MCAP chunk: a truncated file loses at most the
/// chunk being written (about one stereo pair of the demo).
pub const CHUNK_SIZE: u64 = 128 * 1024;

/// Why a recording or live view could not start or finish.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// The MCAP file could not be created or written.
    #[error("--record {path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The WebSocket server could not start.
    #[error("--live {addr}: {message}")]
    Live {
        /// The address asked for.
        addr: SocketAddr,
        /// What went wrong.
        message: String,
    },
}

/// The channels, owned by the writer thread.
pub(crate) struct Channels {
    pub(crate) session: Arc<RawChannel>,
    pub(crate) wire: Arc<RawChannel>,
    pub(crate) observation: Arc<RawChannel>,
    pub(crate) plan: Arc<RawChannel>,
    pub(crate) observation_ellipses: Channel<SceneUpdate>,
    pub(crate) map: Channel<SceneUpdate>,
    pub(crate) plan_path: Channel<SceneUpdate>,
    pub(crate) tf: Channel<FrameTransforms>,
    pub(crate) board_log: Channel<Log>,
    pub(crate) events: Channel<Log>,
    pub(crate) left: Channel<RawImage>,
    pub(crate) right: Channel<RawImage>,
}

/// A recording (MCAP) and/or live view (Foxglove WebSocket) of a run.
pub struct FoxgloveRecorder {
    // Kept for the channels' lifetime.
    _context: Arc<Context>,
    writer: Mutex<Option<JoinHandle<()>>>,
    shared: Arc<Shared>,
    mcap: Mutex<Option<(PathBuf, McapWriterHandle<BufWriter<File>>)>>,
    server: Mutex<Option<WebSocketServerHandle>>,
}

/// Unix nanoseconds now (0 before 1970).
pub fn now_nanos() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos().min(u64::MAX as u128) as u64)
}

fn json_channel(ctx: &Arc<Context>, topic: &'static str) -> Result<Arc<RawChannel>, String> {
    let schema = Schema::new(
        topics::schema_name(topic).unwrap_or("glance"),
        "jsonschema",
        topics::json_schema(topic)
            .unwrap_or("{}")
            .as_bytes()
            .to_vec(),
    );
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(schema)
        .build_raw()
        .map_err(|e| format!("channel {topic}: {e}"))
}

impl FoxgloveRecorder {
    /// Record to `record` (created; an existing file is replaced) and/or
    /// serve the live view on `live`.
    pub fn start(record: Option<&Path>, live: Option<SocketAddr>) -> Result<Self, RecordError> {
        let ctx = Context::new();
        let file_err = |path: &Path, message: String| RecordError::File {
            path: path.to_path_buf(),
            message,
        };
        let mcap = match record {
            Some(path) => {
                // zstd's fastest level: compression is the writer's
                // largest cost at the default level (3).
                let options = McapWriteOptions::new()
                    .compression(Some(McapCompression::Zstd))
                    .compression_level(1)
                    .chunk_size(Some(CHUNK_SIZE))
                    .profile("glance");
                let handle = ctx
                    .mcap_writer_with_options(options)
                    .create(BufWriter::new(
                        File::create(path).map_err(|e| file_err(path, e.to_string()))?,
                    ))
                    .map_err(|e| file_err(path, e.to_string()))?;
                Some((path.to_path_buf(), handle))
            }
            None => None,
        };
        let server = match live {
            Some(addr) => Some(
                ctx.websocket_server()
                    .name("glance")
                    .bind(addr.ip().to_string(), addr.port())
                    .start_blocking()
                    .map_err(|e| RecordError::Live {
                        addr,
                        message: e.to_string(),
                    })?,
            ),
            None => None,
        };
        let other_err = |message: String| match (record, live) {
            (Some(p), _) => file_err(p, message),
            (None, Some(addr)) => RecordError::Live { addr, message },
            (None, None) => file_err(Path::new(""), message),
        };
        let json = |t| json_channel(&ctx, t).map_err(other_err);
        let ch = Channels {
            session: json(topics::SESSION)?,
            wire: json(topics::WIRE)?,
            observation: json(topics::OBSERVATION)?,
            plan: json(topics::PLAN)?,
            observation_ellipses: ctx.channel_builder(topics::OBSERVATION_ELLIPSES).build(),
            map: ctx.channel_builder(topics::MAP).build(),
            plan_path: ctx.channel_builder(topics::PLAN_PATH).build(),
            tf: ctx.channel_builder(topics::TF).build(),
            board_log: ctx.channel_builder(topics::BOARD_LOG).build(),
            events: ctx.channel_builder(topics::EVENTS).build(),
            left: ctx.channel_builder(topics::CAMERA_LEFT).build(),
            right: ctx.channel_builder(topics::CAMERA_RIGHT).build(),
        };
        let shared = Arc::new(Shared::default());
        let writer = std::thread::Builder::new()
            .name("glance-recorder".into())
            .spawn({
                let shared = shared.clone();
                move || writer::run(ch, shared)
            })
            .map_err(|e| other_err(format!("writer thread: {e}")))?;
        Ok(Self {
            _context: ctx,
            writer: Mutex::new(Some(writer)),
            shared,
            mcap: Mutex::new(mcap),
            server: Mutex::new(server),
        })
    }

    /// The live view's port (when serving; useful with port 0).
    pub fn live_port(&self) -> Option<u16> {
        self.server
            .lock()
            .ok()
            .and_then(|s| s.as_ref().map(|s| s.port()))
    }

    /// The writer's counts: messages written and dropped (a full queue),
    /// the queue's peak, and (after [`finish`](Self::finish)) the writer
    /// thread's CPU time.
    pub fn stats(&self) -> WriterStats {
        self.shared.stats()
    }

    /// Write everything queued, close the MCAP file (its summary written)
    /// and stop the live view. Returns the file and its size in bytes,
    /// when recording. Messages reported after it are dropped (and
    /// counted).
    pub fn finish(&self) -> Result<Option<(PathBuf, u64)>, RecordError> {
        // The writer ends once the queue is closed and drained.
        self.shared.close();
        let writer = self.writer.lock().ok().and_then(|mut w| w.take());
        let joined = writer.map(|w| w.join());
        if let Ok(mut s) = self.server.lock() {
            if let Some(s) = s.take() {
                drop(s.stop());
            }
        }
        let taken = self.mcap.lock().ok().and_then(|mut m| m.take());
        let Some((path, handle)) = taken else {
            return Ok(None);
        };
        let err = |message: String| RecordError::File {
            path: path.clone(),
            message,
        };
        handle.close().map_err(|e| err(e.to_string()))?;
        if let Some(Err(_)) = joined {
            return Err(err("the recorder's writer thread panicked".into()));
        }
        let size = std::fs::metadata(&path)
            .map_err(|e| err(e.to_string()))?
            .len();
        Ok(Some((path, size)))
    }

    fn send(&self, msg: Msg) {
        self.shared.enqueue(msg);
    }
}

impl Drop for FoxgloveRecorder {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

fn plan_record_from(
    seq: u16,
    pose: &Pose,
    outcome: Result<(&Plan, &[String]), &NoPlan>,
) -> PlanRecord {
    let (outcome_name, error, unseen, plan) = match outcome {
        Ok((plan, unseen)) => (
            "plan",
            None,
            unseen.to_vec(),
            serde_json::to_value(plan).ok(),
        ),
        Err(NoPlan::NoGapSeen) => ("no_gap_seen", None, Vec::new(), None),
        Err(NoPlan::Problem(e)) => ("problem", Some(e.clone()), Vec::new(), None),
    };
    PlanRecord {
        seq,
        pose: *pose,
        outcome: outcome_name.into(),
        error,
        unseen,
        plan,
    }
}

/// The JSON of a planning step (what `glance replay` computes again).
pub fn plan_record(seq: u16, pose: &Pose, outcome: &PlanOutcome) -> PlanRecord {
    plan_record_from(
        seq,
        pose,
        outcome.as_ref().map(|(_, p, u)| (p, u.as_slice())),
    )
}

/// [`plan_record`] of a queued planning step.
pub(crate) fn plan_record_of(seq: u16, pose: &Pose, plan: &PlanMsg) -> PlanRecord {
    plan_record_from(seq, pose, plan.as_ref().map(|(p, u)| (p, u.as_slice())))
}

/// The observation's JSON (the daemon's `observation` event with every
/// mixture in the world frame).
pub fn observation_record(
    obs: &WireObservation,
    pose: &Pose,
    stats: &LinkStats,
) -> serde_json::Value {
    serde_json::to_value(observation_event(obs, pose, stats, true)).unwrap_or_default()
}

// Each method copies what it is told (a frame's bytes, the observation,
// the map's hypotheses, the plan) and queues it; nothing is serialised here.
impl Recorder for FoxgloveRecorder {
    fn wire(&self, f: &WireFrame<'_>) {
        self.send(Msg::Wire {
            t: now_nanos(),
            bytes: f.bytes.to_vec(),
            cut: f.cut,
            stats: f.stats.clone(),
        });
    }

    fn session(&self, s: &Session<'_>) {
        let rec = SessionRecord {
            protocol_version: s.hello.protocol_version,
            board: s.hello.board.as_str().to_string(),
            firmware: format!(
                "{}.{}.{}",
                s.hello.firmware.major, s.hello.firmware.minor, s.hello.firmware.patch
            ),
            glance_version: env!("CARGO_PKG_VERSION").to_string(),
            rig: *s.rig,
            prior: s.prior.cloned(),
            planner: PlannerRecord::from(s.options),
        };
        self.send(Msg::Session {
            t: now_nanos(),
            rec: Box::new(rec),
        });
    }

    fn observation(&self, obs: &WireObservation, pose: &Pose, stats: &LinkStats) {
        self.send(Msg::Observation {
            t: now_nanos(),
            obs: obs.clone(),
            pose: *pose,
            stats: stats.clone(),
        });
    }

    fn map(&self, _seq: u16, map: &WorldMap) {
        let t = now_nanos();
        let features = map
            .features()
            .map(|f| {
                (
                    f.id,
                    f.p_none,
                    f.hypotheses
                        .iter()
                        .map(|h| (h.weight, h.position))
                        .collect(),
                )
            })
            .collect();
        self.send(Msg::Map { t, features });
    }

    fn plan(&self, seq: u16, pose: &Pose, outcome: &PlanOutcome) {
        let t = now_nanos();
        let plan = match outcome {
            Ok((_, plan, unseen)) => Ok((plan.clone(), unseen.clone())),
            Err(e) => Err(e.clone()),
        };
        self.send(Msg::Plan {
            t,
            seq,
            pose: *pose,
            plan: Box::new(plan),
        });
    }

    fn board_log(&self, line: &str) {
        // defmt lines start with their level (`INFO message`).
        let level = match line.split_whitespace().next() {
            Some("TRACE" | "DEBUG") => 1,
            Some("WARN") => 3,
            Some("ERROR") => 4,
            _ => 2,
        };
        self.send(Msg::Log {
            t: now_nanos(),
            board: true,
            level,
            text: line.to_string(),
        });
    }

    fn event(&self, level: u8, text: &str) {
        self.send(Msg::Log {
            t: now_nanos(),
            board: false,
            level,
            text: text.to_string(),
        });
    }

    fn images(&self, _frame_id: u32, width: u32, height: u32, left: &[u8], right: &[u8]) {
        self.send(Msg::Images {
            t: now_nanos(),
            width,
            height,
            left: left.to_vec(),
            right: right.to_vec(),
        });
    }

    fn pose(&self, pose: &Pose) {
        self.send(Msg::Pose {
            t: now_nanos(),
            pose: *pose,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finishing_writes_everything_queued_in_order() {
        let path =
            std::env::temp_dir().join(format!("glance-recorder-flush-{}.mcap", std::process::id()));
        let rec = FoxgloveRecorder::start(Some(&path), None).unwrap();
        for i in 0..5000 {
            rec.event(2, &format!("event {i}"));
        }
        let (_, size) = rec.finish().unwrap().unwrap();
        // Reported after finishing: dropped, and counted.
        rec.event(2, "late");
        let stats = rec.stats();
        assert_eq!(stats.written, 5000);
        assert_eq!(stats.dropped, 1);
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len() as u64, size);
        let texts: Vec<String> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap())
            .filter(|m| m.channel.topic == topics::EVENTS)
            .map(|m| String::from_utf8_lossy(&m.data).into_owned())
            .collect();
        assert_eq!(texts.len(), 5000);
        for (i, t) in texts.iter().enumerate() {
            assert!(t.contains(&format!("event {i}")), "{i}: {t}");
        }
        let _ = std::fs::remove_file(&path);
    }
}
