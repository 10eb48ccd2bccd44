//! Talking to the firmware on QEMU's mps2-an386 board from a test.
//!
//! * [`board_elf`], [`stm32f4_elf`]: the board ELFs that `cargo xtask test`
//!   builds before the tests.
//! * [`stereo_pair_320x240`]: a real stereo pair from the stereo data folder
//!   as 8-bit grey, area-resampled to the board's 320×240 (the same
//!   conversion `glance eval stereo --board` uses).
//! * [`write_rows_file`], [`write_frames_file`]: the board's row file
//!   ([`glance_sim::qemu::rows`]).
//! * [`spawn`], [`spawn_netduinoplus2`]: QEMU started through the
//!   project's launcher ([`glance_sim::qemu::QemuRun`]), its link on a pty;
//!   [`QemuBoard`] also opens the pty (`serialport`, raw) and speaks frames.
//! * [`decode_defmt`]: the defmt log, decoded with the ELF's table.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::time::{Duration, Instant};

use glance_link::defmt_log::DefmtLog;
use glance_protocol::{
    encode_frame_vec, BoardMessage, Configuration, ErrorCode, FrameDecoder, HostMessage,
    CONNECTION_PREAMBLE,
};
use glance_sim::qemu::{self as launcher, rows, Echo, QemuRun};

pub use glance_sim::qemu::QemuProcess;

/// Board image size.
pub const W: usize = 320;
/// Board image height.
pub const H: usize = 240;

/// How long QEMU may take to name its pty.
const PTY_LIMIT: Duration = Duration::from_secs(10);

/// The repository root.
pub fn repo_root() -> PathBuf {
    launcher::repo_root()
}

/// The mps2-an386 ELF, if it has been built: `GLANCE_QEMU_ELF` (which
/// `cargo xtask test` sets to the ELF it built), else
/// `boards/target/thumbv7em-none-eabihf/release/glance-mps2-an386`.
pub fn board_elf() -> Option<PathBuf> {
    let p = launcher::elf_path(&repo_root());
    p.is_file().then_some(p)
}

/// The STM32F4 board's ELF (NUCLEO-F446RE), if it has been built:
/// `GLANCE_STM32F4_ELF` (which `cargo xtask test` sets), else
/// `boards/target/thumbv7em-none-eabihf/release/glance-stm32f4`.
pub fn stm32f4_elf() -> Option<PathBuf> {
    let p = launcher::stm32f4_elf_path(&repo_root());
    p.is_file().then_some(p)
}

/// Whether `qemu-system-arm` can be started.
pub fn have_qemu() -> bool {
    launcher::qemu_available()
}

/// Record a skipped test in `GLANCE_SKIP_LOG` (and on stderr).
pub fn skip(test: &str, reason: &str) {
    eprintln!("{test}: skipped: {reason}");
    if let Some(log) = std::env::var_os("GLANCE_SKIP_LOG") {
        if let Ok(mut f) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
        {
            let _ = writeln!(f, "{test}: {reason}");
        }
    }
}

/// The stereo data folder (`GLANCE_STEREO_DATA`, else `../shared/data/stereo`).
pub fn stereo_dir() -> PathBuf {
    std::env::var_os("GLANCE_STEREO_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join("../shared/data/stereo"))
}

/// An 8-bit grey image (the host's evaluation loader and resampler).
pub use glance_eval::image::GreyImage as Grey;

/// The pair `scene` (`left.png`, `right.png`) as 320×240 grey, or why not:
/// decoded by `glance_eval::image` (BT.601 luma for colour) and
/// area-averaged by [`Grey::resample`].
pub fn stereo_pair_320x240(scene: &str) -> Result<(Grey, Grey), String> {
    let dir = stereo_dir().join(scene);
    let load =
        |name: &str| glance_eval::image::read_grey_png(&dir.join(name)).map_err(|e| e.to_string());
    let (l, r) = (load("left.png")?, load("right.png")?);
    Ok((l.resample(W, H), r.resample(W, H)))
}

/// Write a row file holding one stereo frame.
pub fn write_rows_file(path: &Path, left: &Grey, right: &Grey) -> Result<(), String> {
    write_frames_file(path, &[(left.clone(), right.clone())])
}

/// Write a row file of several stereo frames, all of the first frame's
/// size.
pub fn write_frames_file(path: &Path, frames: &[(Grey, Grey)]) -> Result<(), String> {
    let (w, h) = frames.first().map_or((0, 0), |(l, _)| (l.width, l.height));
    let pairs: Vec<rows::FramePair<'_>> = frames
        .iter()
        .map(|(l, r)| (l.data.as_slice(), r.data.as_slice()))
        .collect();
    rows::write(path, w, h, &pairs)
}

/// Start QEMU's mps2-an386 (UART0 on a pty, UART1 into `defmt_log`,
/// semihosting words `words`) and wait until it names the pty; its
/// semihosting output goes to stderr.
pub fn spawn(elf: &Path, words: &[String], defmt_log: &Path) -> Result<QemuProcess, String> {
    let run = QemuRun::mps2(elf, Some(defmt_log.to_path_buf()), words.to_vec());
    QemuProcess::spawn(&run, Echo::Stderr, PTY_LIMIT)
}

/// Start QEMU's netduinoplus2 (an STM32F405) on `elf` with USART2, the
/// NUCLEO-F446RE's link, on a pty (QEMU's serial ports follow the SoC's
/// USART order: USART1 is the first, unused here).
pub fn spawn_netduinoplus2(elf: &Path) -> Result<QemuProcess, String> {
    QemuProcess::spawn(&QemuRun::netduinoplus2(elf), Echo::Stderr, PTY_LIMIT)
}

/// A running QEMU board with its link open.
pub struct QemuBoard {
    process: QemuProcess,
    port: Box<dyn serialport::SerialPort>,
    decoder: FrameDecoder<BoardMessage>,
    seq: u16,
    /// UART1's defmt stream file.
    pub defmt_log: PathBuf,
    /// The pty QEMU named.
    pub pty: String,
}

impl QemuBoard {
    /// Start the board on `elf` with the semihosting words `words`
    /// (e.g. `rows=/path`), UART1's log into `defmt_log`.
    pub fn start(elf: &Path, words: &[String], defmt_log: &Path) -> Result<Self, String> {
        let process = spawn(elf, words, defmt_log)?;
        Self::attach(process, defmt_log)
    }

    /// Open the link of an already started QEMU (`defmt_log`: where its
    /// defmt stream goes, if anywhere).
    pub fn attach(process: QemuProcess, defmt_log: &Path) -> Result<Self, String> {
        let pty = process.pty.clone();
        let port = serialport::new(&pty, 115_200)
            .timeout(Duration::from_millis(50))
            .open()
            .map_err(|e| format!("cannot open {pty}: {e}"))?;
        Ok(QemuBoard {
            process,
            port,
            decoder: FrameDecoder::new(),
            seq: 0,
            defmt_log: defmt_log.to_path_buf(),
            pty,
        })
    }

    /// Write raw bytes to the link.
    pub fn send_raw(&mut self, bytes: &[u8]) -> Result<(), String> {
        self.port.write_all(bytes).map_err(|e| e.to_string())?;
        self.port.flush().map_err(|e| e.to_string())
    }

    /// Send the connection preamble.
    pub fn connect(&mut self) -> Result<(), String> {
        self.send_raw(&CONNECTION_PREAMBLE)
    }

    /// Send one host message.
    pub fn send(&mut self, msg: &HostMessage) -> Result<(), String> {
        let bytes = encode_frame_vec(self.seq, msg).map_err(|e| format!("{e:?}"))?;
        self.seq = self.seq.wrapping_add(1);
        self.send_raw(&bytes)
    }

    /// Receive board messages until `stop` says so or `limit` passes.
    /// Frame errors fail the call (the board must send clean frames).
    pub fn receive_until(
        &mut self,
        limit: Duration,
        mut stop: impl FnMut(&BoardMessage) -> bool,
    ) -> Result<Vec<BoardMessage>, String> {
        let start = Instant::now();
        let mut out = Vec::new();
        let mut buf = [0u8; 512];
        while start.elapsed() < limit {
            let n = match self.port.read(&mut buf) {
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => 0,
                Err(e) => return Err(format!("reading the pty: {e}")),
            };
            if let Some(status) = self.process.try_wait() {
                return Err(format!("QEMU ended with {status}"));
            }
            let mut failed = None;
            let mut done = false;
            for r in self.decoder.feed(&buf[..n]) {
                match r {
                    Ok(frame) => {
                        done |= stop(&frame.message);
                        out.push(frame.message);
                    }
                    Err(e) => failed = Some(format!("bad frame from the board: {e:?}")),
                }
            }
            if let Some(e) = failed {
                return Err(e);
            }
            if done {
                return Ok(out);
            }
        }
        Err(format!(
            "no reply within {limit:?}; received so far: {out:?}"
        ))
    }

    /// Send the preamble and `Identify` every half second until a `Hello`
    /// comes back (bytes sent before the firmware has enabled its UART
    /// are lost, and QEMU names the pty before the guest runs), within
    /// `limit`.
    pub fn wait_for_hello(&mut self, limit: Duration) -> Result<(), String> {
        let start = Instant::now();
        loop {
            self.connect()?;
            self.send(&HostMessage::Identify)?;
            let step = Duration::from_millis(500);
            if self
                .receive_until(step, |m| matches!(m, BoardMessage::Hello(_)))
                .is_ok()
            {
                return Ok(());
            }
            if start.elapsed() > limit {
                return Err(format!("no Hello within {limit:?}"));
            }
        }
    }

    /// Send garbage and a frame with a broken CRC; the board must answer
    /// with an `Error(FRAME)` within `limit`.
    pub fn garbage_gets_a_frame_error(&mut self, limit: Duration) -> Result<(), String> {
        self.send_raw(&[0x13, 0x37, 0xff, 0x00, 0x05, 0x83, 0x01, 0x01, 0x99, 0x00])?;
        let got = self.receive_until(limit, |m| matches!(m, BoardMessage::Error(_)))?;
        if got
            .iter()
            .any(|m| matches!(m, BoardMessage::Error(e) if e.code == ErrorCode::FRAME))
        {
            Ok(())
        } else {
            Err(format!("no FRAME error for the garbage: {got:?}"))
        }
    }

    /// Send `Configure(t)`, which the board must refuse within `limit`;
    /// returns the field index its `Error(BAD_CONFIG)` names.
    pub fn refused_config_field(
        &mut self,
        t: Configuration,
        limit: Duration,
    ) -> Result<u32, String> {
        self.send(&HostMessage::Configure(t))?;
        let got = self.receive_until(
            limit,
            |m| matches!(m, BoardMessage::Error(e) if e.code == ErrorCode::BAD_CONFIG),
        )?;
        match got.last() {
            Some(BoardMessage::Error(e)) => Ok(e.detail),
            other => Err(format!("no BAD_CONFIG: {other:?}")),
        }
    }

    /// Send `Ping(nonce)`; the board must answer with the same nonce's
    /// `Pong` within `limit`.
    pub fn answers_ping(&mut self, nonce: u32, limit: Duration) -> Result<(), String> {
        self.send(&HostMessage::Ping { nonce })?;
        let got = self.receive_until(limit, |m| matches!(m, BoardMessage::Pong(_)))?;
        match got.last() {
            Some(BoardMessage::Pong(p)) if p.nonce == nonce => Ok(()),
            other => Err(format!("no Pong for nonce {nonce:#x}: {other:?}")),
        }
    }

    /// Stop QEMU and return its exit status, if it had ended.
    pub fn stop(self) -> Option<ExitStatus> {
        self.process.stop()
    }
}

/// Decode a defmt stream with `elf`'s table: one `LEVEL message` string
/// per log frame (`PRINT` for `println!`); an error if any frame does not
/// decode.
pub fn decode_defmt(elf: &Path, stream: &[u8]) -> Result<Vec<String>, String> {
    let out = DefmtLog::from_elf(elf)?.feed(stream);
    if out.undecodable > 0 {
        return Err(format!("{} defmt frames do not decode", out.undecodable));
    }
    Ok(out.lines)
}

/// Run QEMU to completion on `elf` with `words` (no link) and return its
/// exit status and stdout, within `limit`.
pub fn run_to_exit(
    elf: &Path,
    words: &[String],
    limit: Duration,
) -> Result<(ExitStatus, String), String> {
    let mut run = QemuRun::mps2(elf, None, words.to_vec());
    run.serial[0] = launcher::Serial::Null;
    launcher::run_to_exit(&run, limit)
}
