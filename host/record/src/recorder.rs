//! [`FoxgloveRecorder`]: the [`Recorder`] of `--record FILE.mcap` and
//! `--live ADDR`, one Foxglove SDK context whose channels
//! ([`crate::topics`]) go to an MCAP file, a WebSocket server, or both.
//! Each message's log time is the wall clock when the run reported it.

use std::fs::File;
use std::io::BufWriter;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};

use base64::Engine;
use foxglove::messages::{FrameTransforms, Log, RawImage, SceneUpdate};
use foxglove::{
    Channel, Context, McapCompression, McapWriteOptions, McapWriterHandle, PartialMetadata,
    RawChannel, Schema, WebSocketServerHandle,
};

use glance_link::daemon::observation_event;
use glance_link::link::WireObservation;
use glance_link::record::{PlanOutcome, Recorder, Session, WireFrame};
use glance_link::wire::world_hypotheses;
use glance_link::LinkStats;
use glance_model::fusion::WorldMap;
use glance_model::geometry::Pose;

use crate::scene;
use crate::topics::{self, PlanRecord, PlannerRecord, SessionRecord, WireRecord};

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

struct Channels {
    session: Arc<RawChannel>,
    wire: Arc<RawChannel>,
    observation: Arc<RawChannel>,
    plan: Arc<RawChannel>,
    observation_ellipses: Channel<SceneUpdate>,
    map: Channel<SceneUpdate>,
    plan_path: Channel<SceneUpdate>,
    tf: Channel<FrameTransforms>,
    board_log: Channel<Log>,
    events: Channel<Log>,
    left: Channel<RawImage>,
    right: Channel<RawImage>,
}

/// A recording (MCAP) and/or live view (Foxglove WebSocket) of a run.
pub struct FoxgloveRecorder {
    // Kept for the channels' lifetime.
    _context: Arc<Context>,
    ch: Channels,
    mcap: Mutex<Option<(PathBuf, McapWriterHandle<BufWriter<File>>)>>,
    server: Mutex<Option<WebSocketServerHandle>>,
    mount_height: Mutex<f64>,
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
                // zstd's fastest level: compression is the recorder's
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
        let json = |t| {
            json_channel(&ctx, t).map_err(|message| match (record, live) {
                (Some(p), _) => file_err(p, message),
                (None, Some(addr)) => RecordError::Live { addr, message },
                (None, None) => file_err(Path::new(""), message),
            })
        };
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
        Ok(Self {
            _context: ctx,
            ch,
            mcap: Mutex::new(mcap),
            server: Mutex::new(server),
            mount_height: Mutex::new(glance_model::rig::Rig::default().mount_height),
        })
    }

    /// The live view's port (when serving; useful with port 0).
    pub fn live_port(&self) -> Option<u16> {
        self.server
            .lock()
            .ok()
            .and_then(|s| s.as_ref().map(|s| s.port()))
    }

    /// Close the MCAP file (its summary written) and stop the live view.
    /// Returns the file and its size in bytes, when recording.
    pub fn finish(&self) -> Result<Option<(PathBuf, u64)>, RecordError> {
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
        let size = std::fs::metadata(&path)
            .map_err(|e| err(e.to_string()))?
            .len();
        Ok(Some((path, size)))
    }

    fn json<T: serde::Serialize>(ch: &RawChannel, t: u64, value: &T) {
        if let Ok(bytes) = serde_json::to_vec(value) {
            ch.log_with_meta(&bytes, PartialMetadata::with_log_time(t));
        }
    }

    fn log(ch: &Channel<Log>, t: u64, level: u8, name: &str, message: &str) {
        ch.log_with_time(
            &Log {
                timestamp: Some(scene::timestamp(t)),
                level: i32::from(level.min(5)),
                message: message.to_string(),
                name: name.to_string(),
                file: String::new(),
                line: 0,
            },
            t,
        );
    }
}

impl Drop for FoxgloveRecorder {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

/// The JSON of a planning step (what `glance replay` computes again).
pub fn plan_record(seq: u16, pose: &Pose, outcome: &PlanOutcome) -> PlanRecord {
    let (outcome_name, error, unseen, plan) = match outcome {
        Ok((_, plan, unseen)) => (
            "plan",
            None,
            unseen.clone(),
            serde_json::to_value(plan).ok(),
        ),
        Err(glance_link::daemon::brain::NoPlan::NoGapSeen) => {
            ("no_gap_seen", None, Vec::new(), None)
        }
        Err(glance_link::daemon::brain::NoPlan::Problem(e)) => {
            ("problem", Some(e.clone()), Vec::new(), None)
        }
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

/// The observation's JSON (the daemon's `observation` event with every
/// mixture in the world frame).
pub fn observation_record(
    obs: &WireObservation,
    pose: &Pose,
    stats: &LinkStats,
) -> serde_json::Value {
    serde_json::to_value(observation_event(obs, pose, stats, true)).unwrap_or_default()
}

impl Recorder for FoxgloveRecorder {
    fn wire(&self, f: &WireFrame<'_>) {
        let t = now_nanos();
        let rec = WireRecord {
            bytes: base64::engine::general_purpose::STANDARD.encode(f.bytes),
            cut: f.cut,
            link: f.stats.clone(),
        };
        Self::json(&self.ch.wire, t, &rec);
    }

    fn session(&self, s: &Session<'_>) {
        if let Ok(mut m) = self.mount_height.lock() {
            *m = s.rig.mount_height;
        }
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
        Self::json(&self.ch.session, now_nanos(), &rec);
    }

    fn observation(&self, obs: &WireObservation, pose: &Pose, stats: &LinkStats) {
        let t = now_nanos();
        Self::json(
            &self.ch.observation,
            t,
            &observation_record(obs, pose, stats),
        );
        let hyps: Vec<Vec<(f64, glance_model::gauss::Gaussian2)>> = obs
            .mixtures
            .iter()
            .map(|m| world_hypotheses(pose, m))
            .collect();
        let update = scene::mixtures_update(
            t,
            "mixture ",
            (1.0, 0.5, 0.0),
            obs.mixtures.iter().zip(&hyps).map(|(m, hs)| {
                (
                    u32::from(m.segment_index),
                    hs.iter().map(|(w, g)| (*w, g)).collect(),
                )
            }),
        );
        self.ch.observation_ellipses.log_with_time(&update, t);
    }

    fn map(&self, _seq: u16, map: &WorldMap) {
        let t = now_nanos();
        let update = scene::mixtures_update(
            t,
            "feature ",
            (0.2, 0.5, 1.0),
            map.features().map(|f| {
                (
                    f.id,
                    f.hypotheses
                        .iter()
                        .map(|h| (h.weight, &h.position))
                        .collect(),
                )
            }),
        );
        self.ch.map.log_with_time(&update, t);
    }

    fn plan(&self, seq: u16, pose: &Pose, outcome: &PlanOutcome) {
        let t = now_nanos();
        Self::json(&self.ch.plan, t, &plan_record(seq, pose, outcome));
        if let Ok((_, plan, _)) = outcome {
            self.ch
                .plan_path
                .log_with_time(&scene::plan_update(t, pose, plan), t);
        }
    }

    fn board_log(&self, line: &str) {
        // defmt lines start with their level (`INFO message`).
        let level = match line.split_whitespace().next() {
            Some("TRACE" | "DEBUG") => 1,
            Some("WARN") => 3,
            Some("ERROR") => 4,
            _ => 2,
        };
        Self::log(&self.ch.board_log, now_nanos(), level, "board", line);
    }

    fn event(&self, level: u8, text: &str) {
        Self::log(&self.ch.events, now_nanos(), level, "glance", text);
    }

    fn images(&self, _frame_id: u32, width: u32, height: u32, left: &[u8], right: &[u8]) {
        let t = now_nanos();
        self.ch
            .left
            .log_with_time(&scene::mono8(t, width, height, left), t);
        self.ch
            .right
            .log_with_time(&scene::mono8(t, width, height, right), t);
    }

    fn pose(&self, pose: &Pose) {
        let t = now_nanos();
        let h = self.mount_height.lock().map_or(0.5, |m| *m);
        self.ch.tf.log_with_time(&scene::transforms(t, pose, h), t);
    }
}
