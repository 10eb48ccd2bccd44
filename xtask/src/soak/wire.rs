//! The soak's faulty wire: a proxy between the board's serial device and
//! the daemon's, on a pseudo-terminal of its own behind a stable path.
//!
//! It carries the bytes both ways, damaging each with probability `R`
//! (half of them replaced by another value, half dropped), and at the
//! times of its [`Schedule`] resets the board (a new board process or
//! thread: it boots at its default configuration, numbers its frames from
//! 0 again and is silent until the host speaks) or pulls the daemon's
//! cable (its pty closes and its path vanishes, to come back on a new pty
//! after `REOPEN_AFTER`). Before any fault, it taps what the board sends:
//! every mixture's digest (`glance_link::daemon::mixture_digest`), so the
//! soak can tell whether every mixture the daemon accepted is one the
//! board sent.

use std::collections::HashSet;
use std::io::{ErrorKind, Read, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use glance_link::daemon::mixture_digest;
use glance_link::Transport;
use glance_model::rng::SeededRng;
use glance_protocol::{BoardMessage, FrameDecoder};
use glance_sim::board::pty::Pty;

/// How long the daemon's cable stays pulled.
pub const REOPEN_AFTER: Duration = Duration::from_millis(500);

/// A board the wire can reset.
pub trait Board: Send {
    /// The board's serial device now.
    fn path(&self) -> String;
    /// Reset: the board starts again from its boot state (a new device
    /// path, possibly).
    fn reset(&mut self) -> Result<(), String>;
}

/// When faults happen, seconds after the start.
#[derive(Clone, Debug, Default)]
pub struct Schedule {
    /// Board resets.
    pub resets: Vec<f64>,
    /// Port reopenings (the daemon's cable pulled and plugged in again).
    pub reopens: Vec<f64>,
}

impl Schedule {
    /// One reset and one reopening in each window of `every` seconds of
    /// the first `seconds − tail` seconds, at random times (the reset in
    /// the window's 15–45 %, the reopening in its 55–80 %).
    pub fn random(seconds: f64, every: f64, tail: f64, rng: &mut SeededRng) -> Self {
        let mut s = Schedule::default();
        let mut start = 0.0;
        while start + every * 0.15 < seconds - tail {
            let r = start + every * rng.uniform(0.15, 0.45);
            let o = start + every * rng.uniform(0.55, 0.8);
            if r < seconds - tail {
                s.resets.push(r);
            }
            if o < seconds - tail {
                s.reopens.push(o);
            }
            start += every;
        }
        s
    }
}

/// What the wire did and saw.
#[derive(Clone, Debug, Default)]
pub struct WireStats {
    /// Board → daemon bytes carried (before faults).
    pub bytes_up: u64,
    /// Daemon → board bytes carried (before faults).
    pub bytes_down: u64,
    /// Bytes damaged (replaced or dropped), both directions.
    pub bytes_damaged: u64,
    /// Bytes the daemon's pty could not take (its buffer full while the
    /// daemon was away): lost, as on a wire.
    pub bytes_unread: u64,
    /// Frames the board sent (intact, before faults).
    pub frames_sent: u64,
    /// Digests of every mixture the board sent.
    pub sent: HashSet<u64>,
    /// When each reset and reopening happened, seconds after the start.
    pub resets_at: Vec<f64>,
    /// See `resets_at`.
    pub reopens_at: Vec<f64>,
    /// Errors of the board or the ptys (a reset that failed, …).
    pub errors: Vec<String>,
}

/// The daemon's end: a pty whose slave is reached by a stable symlink.
struct DaemonEnd {
    pty: Option<Pty>,
    path: PathBuf,
    down_until: Option<Instant>,
}

fn relink(target: &Path, path: &Path) -> std::io::Result<()> {
    let tmp = path.with_extension("new");
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)?;
    std::fs::rename(&tmp, path)
}

fn open_daemon_pty(path: &Path) -> std::io::Result<Pty> {
    let pty = Pty::open()?;
    // Non-blocking master: a daemon that does not read (while it
    // reconnects) must not stall the wire.
    let fd = pty.master.as_raw_fd();
    // SAFETY: fcntl on a descriptor this process owns, with an int flag.
    #[allow(unsafe_code)]
    unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK);
    }
    relink(&pty.slave_path, path)?;
    Ok(pty)
}

/// A running wire (its thread); stopped by [`Wire::stop`].
pub struct Wire {
    pub path: PathBuf,
    stats: Arc<Mutex<WireStats>>,
    stop: Arc<AtomicBool>,
    injecting: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Wire {
    /// Start the wire in front of `board`, the daemon's end at `path`.
    pub fn start(
        board: Box<dyn Board>,
        path: PathBuf,
        fault_rate: f64,
        schedule: Schedule,
        seed: u64,
    ) -> Result<Wire, String> {
        let pty = open_daemon_pty(&path).map_err(|e| format!("daemon pty: {e}"))?;
        let stats = Arc::new(Mutex::new(WireStats::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let injecting = Arc::new(AtomicBool::new(true));
        let end = DaemonEnd {
            pty: Some(pty),
            path: path.clone(),
            down_until: None,
        };
        let (s, st, inj) = (stats.clone(), stop.clone(), injecting.clone());
        let thread = std::thread::Builder::new()
            .name("soak-wire".into())
            .spawn(move || run(board, end, fault_rate, schedule, seed, s, st, inj))
            .map_err(|e| e.to_string())?;
        Ok(Wire {
            path,
            stats,
            stop,
            injecting,
            thread: Some(thread),
        })
    }

    /// A snapshot of the wire's counts.
    pub fn stats(&self) -> WireStats {
        self.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// No more faults from now on (the bytes still flow, undamaged).
    pub fn stop_faults(&self) {
        self.injecting.store(false, Ordering::Relaxed);
    }

    /// Stop the wire (and drop the board).
    pub fn stop(mut self) -> WireStats {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.path);
        self.stats()
    }
}

fn open_board(path: &str) -> Option<Box<dyn Transport>> {
    let mut open = glance_link::serial_opener(path.to_string(), 115_200);
    open().ok()
}

/// Damage `bytes` at `rate` (half replaced, half dropped).
fn damage(bytes: &[u8], rate: f64, rng: &mut SeededRng, damaged: &mut u64) -> Vec<u8> {
    let mut out = Vec::with_capacity(bytes.len());
    for &b in bytes {
        let r = rng.next_f64();
        if r < rate / 2.0 {
            *damaged += 1;
        } else if r < rate {
            *damaged += 1;
            out.push(b ^ ((rng.next_u64() % 255) as u8 + 1));
        } else {
            out.push(b);
        }
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn run(
    mut board: Box<dyn Board>,
    mut end: DaemonEnd,
    rate: f64,
    schedule: Schedule,
    seed: u64,
    stats: Arc<Mutex<WireStats>>,
    stop: Arc<AtomicBool>,
    injecting: Arc<AtomicBool>,
) {
    let t0 = Instant::now();
    let mut rng = SeededRng::new(seed);
    let mut port = open_board(&board.path());
    let mut tap = FrameDecoder::<BoardMessage>::new();
    let (mut resets, mut reopens) = (
        schedule.resets.iter().peekable(),
        schedule.reopens.iter().peekable(),
    );
    let mut buf = [0u8; 512];
    let note = |f: &mut dyn FnMut(&mut WireStats)| {
        if let Ok(mut s) = stats.lock() {
            f(&mut s);
        }
    };
    while !stop.load(Ordering::Relaxed) {
        let now = t0.elapsed().as_secs_f64();
        let faults = injecting.load(Ordering::Relaxed);
        let rate = if faults { rate } else { 0.0 };
        if faults && resets.next_if(|&&t| t <= now).is_some() {
            port = None;
            let r = board.reset();
            note(&mut |s| {
                s.resets_at.push(now);
                if let Err(e) = &r {
                    s.errors.push(format!("reset: {e}"));
                }
            });
            tap = FrameDecoder::new();
        }
        if faults && reopens.next_if(|&&t| t <= now).is_some() {
            end.pty = None;
            let _ = std::fs::remove_file(&end.path);
            end.down_until = Some(Instant::now() + REOPEN_AFTER);
            note(&mut |s| s.reopens_at.push(now));
        }
        if end.down_until.is_some_and(|t| Instant::now() >= t) {
            match open_daemon_pty(&end.path) {
                Ok(p) => {
                    end.pty = Some(p);
                    end.down_until = None;
                }
                Err(e) => note(&mut |s| s.errors.push(format!("reopen: {e}"))),
            }
        }
        if port.is_none() {
            port = open_board(&board.path());
            if port.is_none() {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
        }
        // Board → daemon (the board's read times out after 20 ms).
        let mut lost_board = false;
        if let Some(p) = port.as_mut() {
            match p.read(&mut buf) {
                Ok(0) => lost_board = true,
                Ok(n) => {
                    let bytes = &buf[..n];
                    let mut frames = 0u64;
                    let mut digests = Vec::new();
                    for f in tap.feed(bytes).flatten() {
                        frames += 1;
                        if let BoardMessage::Mixture(m) = &f.message {
                            digests.push(mixture_digest(m));
                        }
                    }
                    let mut damaged = 0u64;
                    let out = damage(bytes, rate, &mut rng, &mut damaged);
                    let mut unread = 0u64;
                    match end.pty.as_mut() {
                        Some(pty) => match pty.master.write(&out) {
                            Ok(k) => unread += (out.len() - k) as u64,
                            Err(_) => unread += out.len() as u64,
                        },
                        None => unread += out.len() as u64,
                    }
                    note(&mut |s| {
                        s.bytes_up += n as u64;
                        s.bytes_damaged += damaged;
                        s.bytes_unread += unread;
                        s.frames_sent += frames;
                        s.sent.extend(digests.iter().copied());
                    });
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                    ) => {}
                Err(_) => lost_board = true,
            }
        }
        if lost_board {
            port = None;
        }
        // Daemon → board.
        if let Some(pty) = end.pty.as_mut() {
            match pty.master.read(&mut buf) {
                Ok(n) if n > 0 => {
                    let mut damaged = 0u64;
                    let out = damage(&buf[..n], rate, &mut rng, &mut damaged);
                    if let Some(p) = port.as_mut() {
                        let _ = p.write_all(&out).and_then(|()| p.flush());
                    }
                    note(&mut |s| {
                        s.bytes_down += n as u64;
                        s.bytes_damaged += damaged;
                    });
                }
                _ => {}
            }
        }
    }
}
