//! The recorder's writer thread and the bounded queue in front of it.
//!
//! The run's thread (the daemon's: link, fusion, planning) only copies what
//! it reports into an owned message and queues it; serialising (JSON,
//! protobuf), the MCAP writer, zstd and the live view's sends all happen on
//! the writer thread, in the order the messages were queued. The run's
//! thread never wakes the writer: it appends to the queue under a lock the
//! writer holds only to take the batch, and the writer takes a batch every
//! [`WRITER_PERIOD`]. The queue is bounded ([`QUEUE_MAX_MESSAGES`],
//! [`QUEUE_MAX_BYTES`]): a message that does not fit is dropped at once,
//! never waited for, and counted ([`WriterStats::dropped`]); the writer
//! logs the count on `/glance/events` when the recording is closed, and
//! `glance` prints it.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use base64::Engine;
use foxglove::messages::Log;
use foxglove::{Channel, PartialMetadata, RawChannel};

use glance_link::daemon::brain::NoPlan;
use glance_link::link::WireObservation;
use glance_link::wire::world_hypotheses;
use glance_link::LinkStats;
use glance_model::gauss::Gaussian2;
use glance_model::geometry::Pose;
use glance_planner::Plan;

use crate::recorder::{observation_record, Channels};
use crate::scene;
use crate::topics::{SessionRecord, WireRecord};

/// Messages the queue holds at most.
pub const QUEUE_MAX_MESSAGES: usize = 65_536;
/// Payload bytes (frames, images, log text) the queue holds at most.
pub const QUEUE_MAX_BYTES: usize = 64 << 20;

/// A plan step as queued: the plan and the unseen gaps, or why none.
pub(crate) type PlanMsg = Result<(Plan, Vec<String>), NoPlan>;

/// A map feature as the writer draws it: id, `p_none` and its hypotheses
/// `(weight, world-frame Gaussian)`.
pub(crate) type MapFeatureRecord = (u32, f64, Vec<(f64, Gaussian2)>);

/// One thing the run reported, owned, with its log time (Unix ns).
pub(crate) enum Msg {
    /// A frame received (or cut off).
    Wire {
        t: u64,
        bytes: Vec<u8>,
        cut: bool,
        stats: LinkStats,
    },
    /// The session (already an owned record: once per handshake).
    Session { t: u64, rec: Box<SessionRecord> },
    /// An accepted observation.
    Observation {
        t: u64,
        obs: WireObservation,
        pose: Pose,
        stats: LinkStats,
    },
    /// The fused map: each feature's id, `p_none` and hypotheses.
    Map {
        t: u64,
        features: Vec<MapFeatureRecord>,
    },
    /// A planning step.
    Plan {
        t: u64,
        seq: u16,
        pose: Pose,
        plan: Box<PlanMsg>,
    },
    /// A board log line, or one of the run's events.
    Log {
        t: u64,
        board: bool,
        level: u8,
        text: String,
    },
    /// A stereo pair (the demo).
    Images {
        t: u64,
        width: u32,
        height: u32,
        left: Vec<u8>,
        right: Vec<u8>,
    },
    /// The robot pose.
    Pose { t: u64, pose: Pose },
}

impl Msg {
    /// The payload bytes the queue's byte bound counts.
    fn weight(&self) -> usize {
        let body = match self {
            Msg::Wire { bytes, .. } => bytes.len(),
            Msg::Observation { obs, .. } => obs.mixtures.len() * 256,
            Msg::Map { features, .. } => features.iter().map(|(_, _, h)| 64 * h.len()).sum(),
            Msg::Log { text, .. } => text.len(),
            Msg::Images { left, right, .. } => left.len() + right.len(),
            Msg::Session { .. } | Msg::Plan { .. } | Msg::Pose { .. } => 0,
        };
        body + 64
    }
}

/// What the writer did, for the bench and for `glance`'s last line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WriterStats {
    /// Messages the writer thread logged.
    pub written: u64,
    /// Messages dropped because the queue was full (or the recording
    /// already closed).
    pub dropped: u64,
    /// The most messages the queue held at once.
    pub peak_queued: u64,
    /// The writer thread's CPU time, nanoseconds (known once it ended).
    pub writer_cpu_ns: u64,
}

/// How long the writer sleeps between batches: the live view's latency
/// and the file's, never the run's (the run's thread wakes nobody).
pub const WRITER_PERIOD: Duration = Duration::from_millis(20);

#[derive(Default)]
struct Queue {
    msgs: Vec<Msg>,
    bytes: usize,
    closed: bool,
}

/// The queue and the counters the run's thread and the writer share.
pub(crate) struct Shared {
    max_messages: usize,
    max_bytes: usize,
    queue: Mutex<Queue>,
    closed: Condvar,
    written: AtomicU64,
    dropped: AtomicU64,
    peak: AtomicU64,
    writer_cpu_ns: AtomicU64,
}

impl Default for Shared {
    fn default() -> Self {
        Self::with_limits(QUEUE_MAX_MESSAGES, QUEUE_MAX_BYTES)
    }
}

impl Shared {
    fn with_limits(max_messages: usize, max_bytes: usize) -> Self {
        Self {
            max_messages,
            max_bytes,
            queue: Mutex::default(),
            closed: Condvar::new(),
            written: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            peak: AtomicU64::new(0),
            writer_cpu_ns: AtomicU64::new(0),
        }
    }

    /// A snapshot of the counters.
    pub(crate) fn stats(&self) -> WriterStats {
        WriterStats {
            written: self.written.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            peak_queued: self.peak.load(Ordering::Relaxed),
            writer_cpu_ns: self.writer_cpu_ns.load(Ordering::Relaxed),
        }
    }

    /// Queue `msg`, or drop and count it when the queue is full or closed.
    /// Never waits for the writer (only for the lock, which the writer
    /// holds just to take the queued batch).
    pub(crate) fn enqueue(&self, msg: Msg) {
        let w = msg.weight();
        let Ok(mut q) = self.queue.lock() else {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        };
        if q.closed || q.msgs.len() >= self.max_messages || q.bytes + w > self.max_bytes {
            drop(q);
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        q.msgs.push(msg);
        q.bytes += w;
        let n = q.msgs.len() as u64;
        drop(q);
        self.peak.fetch_max(n, Ordering::Relaxed);
    }

    /// Close the queue: the writer writes what is queued and ends.
    pub(crate) fn close(&self) {
        if let Ok(mut q) = self.queue.lock() {
            q.closed = true;
        }
        self.closed.notify_all();
    }

    /// The next batch (empty: closed and drained, the writer ends).
    fn next_batch(&self) -> Vec<Msg> {
        let Ok(mut q) = self.queue.lock() else {
            return Vec::new();
        };
        // Woken by the period's end or by closing, never by a message.
        while q.msgs.is_empty() && !q.closed {
            q = match self.closed.wait_timeout(q, WRITER_PERIOD) {
                Ok((q, _)) => q,
                Err(_) => return Vec::new(),
            };
        }
        q.bytes = 0;
        // The next batch's room allocated here, on the writer's thread.
        let room = q.msgs.len().next_power_of_two();
        std::mem::replace(&mut q.msgs, Vec::with_capacity(room))
    }
}

/// Nanoseconds the calling thread has spent on the CPU (0 where
/// `/proc/thread-self/schedstat` cannot be read).
pub fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|t| t.parse().ok()))
        .unwrap_or(0)
}

/// The writer thread: log every queued message, batch by batch, until the
/// queue is closed and drained; then the dropped count (if any).
pub(crate) fn run(ch: Channels, shared: Arc<Shared>) {
    let mut mount_height = glance_model::rig::Rig::default().mount_height;
    let mut last_t = 0;
    loop {
        let batch = shared.next_batch();
        if batch.is_empty() {
            break;
        }
        let n = batch.len() as u64;
        for msg in batch {
            last_t = write(&ch, &mut mount_height, msg);
        }
        shared.written.fetch_add(n, Ordering::Relaxed);
    }
    let dropped = shared.dropped.load(Ordering::Relaxed);
    if dropped > 0 {
        let text = format!("recorder: {dropped} messages dropped (the writer's queue was full)");
        log(
            &ch.events,
            crate::recorder::now_nanos().max(last_t),
            3,
            "glance",
            &text,
        );
    }
    shared
        .writer_cpu_ns
        .store(thread_cpu_ns(), Ordering::Relaxed);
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

/// Log one message on its channels; its log time.
fn write(ch: &Channels, mount_height: &mut f64, msg: Msg) -> u64 {
    match msg {
        Msg::Wire {
            t,
            bytes,
            cut,
            stats,
        } => {
            let rec = WireRecord {
                bytes: base64::engine::general_purpose::STANDARD.encode(bytes),
                cut,
                link: stats,
            };
            json(&ch.wire, t, &rec);
            t
        }
        Msg::Session { t, rec } => {
            *mount_height = rec.rig.mount_height;
            json(&ch.session, t, &rec);
            t
        }
        Msg::Observation {
            t,
            obs,
            pose,
            stats,
        } => {
            let hyps: Vec<Vec<(f64, Gaussian2)>> = obs
                .mixtures
                .iter()
                .map(|m| world_hypotheses(&pose, m))
                .collect();
            json(&ch.observation, t, &observation_record(&obs, &pose, &stats));
            let update = scene::mixtures_update(
                t,
                "mixture ",
                (1.0, 0.5, 0.0),
                obs.mixtures.iter().zip(&hyps).map(|(m, hs)| {
                    (
                        u32::from(m.segment_index),
                        f64::from(m.p_none()),
                        hs.iter().map(|(w, g)| (*w, g)).collect(),
                    )
                }),
            );
            ch.observation_ellipses.log_with_time(&update, t);
            t
        }
        Msg::Map { t, features } => {
            let update = scene::mixtures_update(
                t,
                "feature ",
                (0.2, 0.5, 1.0),
                features
                    .iter()
                    .map(|(id, p, hs)| (*id, *p, hs.iter().map(|(w, g)| (*w, g)).collect())),
            );
            ch.map.log_with_time(&update, t);
            t
        }
        Msg::Plan { t, seq, pose, plan } => {
            json(
                &ch.plan,
                t,
                &crate::recorder::plan_record_of(seq, &pose, &plan),
            );
            if let Ok((plan, _)) = &*plan {
                ch.plan_path
                    .log_with_time(&scene::plan_update(t, &pose, plan), t);
            }
            t
        }
        Msg::Log {
            t,
            board,
            level,
            text,
        } => {
            if board {
                log(&ch.board_log, t, level, "board", &text);
            } else {
                log(&ch.events, t, level, "glance", &text);
            }
            t
        }
        Msg::Images {
            t,
            width,
            height,
            left,
            right,
        } => {
            ch.left
                .log_with_time(&scene::mono8(t, width, height, &left), t);
            ch.right
                .log_with_time(&scene::mono8(t, width, height, &right), t);
            t
        }
        Msg::Pose { t, pose } => {
            ch.tf
                .log_with_time(&scene::transforms(t, &pose, *mount_height), t);
            t
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(text: &str) -> Msg {
        Msg::Log {
            t: 1,
            board: false,
            level: 2,
            text: text.into(),
        }
    }

    #[test]
    fn a_full_queue_drops_and_counts_and_closing_drains_it() {
        let q = Shared::with_limits(2, QUEUE_MAX_BYTES);
        q.enqueue(event("a"));
        q.enqueue(event("b"));
        q.enqueue(event("c"));
        assert_eq!(q.stats().dropped, 1);
        assert_eq!(q.stats().peak_queued, 2);
        assert_eq!(q.next_batch().len(), 2);
        q.enqueue(event("d"));
        q.close();
        // Closed: what was queued is still written, nothing more is taken.
        q.enqueue(event("e"));
        assert_eq!(q.stats().dropped, 2);
        assert_eq!(q.next_batch().len(), 1);
        assert!(q.next_batch().is_empty());
    }

    #[test]
    fn the_byte_bound_drops_a_large_message() {
        let q = Shared::with_limits(100, 1000);
        q.enqueue(Msg::Images {
            t: 1,
            width: 40,
            height: 20,
            left: vec![0; 800],
            right: vec![0; 800],
        });
        q.enqueue(event("fits"));
        assert_eq!(q.stats().dropped, 1);
        q.close();
        assert_eq!(q.next_batch().len(), 1);
    }
}
