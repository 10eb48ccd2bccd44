//! The ARM firmware in QEMU (`mps2-an386`, Cortex-M4F) as a board: UART0 on
//! a pseudo-terminal (the link), camera rows from a *rows file* read through
//! semihosting (the format of `boards/mps2-an386/src/rows.rs`: magic
//! `GLROWS\0\x01`, `u16` width, `u16` height, `u32` frames, then per frame
//! `height` rows of `[left | right]`; each capture reads the next frame,
//! wrapping). This follows the boards' `cargo xtask qemu` approach.
//!
//! To drive QEMU in a closed loop the host rewrites every frame slot of the
//! rows file with the current view before each capture, so whichever slot
//! the board reads next shows what the robot sees now.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::sim::StereoFrame;

/// Row file magic (format version 1).
pub const ROWS_MAGIC: [u8; 8] = *b"GLROWS\0\x01";

/// The board ELF relative to the repository root.
pub const ELF_REL: &str = "boards/target/thumbv7em-none-eabihf/release/glance-mps2-an386";

/// Where the board ELF is: `GLANCE_QEMU_ELF`, else [`ELF_REL`] under `root`.
pub fn elf_path(root: &Path) -> PathBuf {
    std::env::var_os("GLANCE_QEMU_ELF")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join(ELF_REL))
}

/// True when `qemu-system-arm` runs.
pub fn qemu_available() -> bool {
    Command::new("qemu-system-arm")
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Write `slots` copies of `frame` as a rows file.
pub fn write_rows(path: &Path, frame: &StereoFrame, slots: u32) -> std::io::Result<()> {
    let mut buf = Vec::with_capacity(16 + slots as usize * frame.height * frame.width * 2);
    buf.extend_from_slice(&ROWS_MAGIC);
    buf.extend_from_slice(&(frame.width as u16).to_le_bytes());
    buf.extend_from_slice(&(frame.height as u16).to_le_bytes());
    buf.extend_from_slice(&slots.to_le_bytes());
    for _ in 0..slots {
        for (l, r) in frame.rows() {
            buf.extend_from_slice(l);
            buf.extend_from_slice(r);
        }
    }
    // Write a new file and rename it over the old one: the board never
    // reads a half-written frame.
    let tmp = path.with_extension("tmp");
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&buf)?;
    }
    std::fs::rename(&tmp, path)
}

/// A running QEMU board.
pub struct QemuBoard {
    child: Child,
    /// The pty of UART0.
    pub pty: String,
    /// The rows file.
    pub rows: PathBuf,
    /// Where QEMU writes UART1, the board's defmt log stream.
    pub log: PathBuf,
    log_read: u64,
}

impl QemuBoard {
    /// Start QEMU with `elf`, its camera showing `frame`. The rows file is
    /// kept in `work`.
    pub fn start(elf: &Path, work: &Path, frame: &StereoFrame) -> Result<Self, String> {
        std::fs::create_dir_all(work).map_err(|e| format!("{}: {e}", work.display()))?;
        let rows = work.join("camera.rows");
        write_rows(&rows, frame, 1).map_err(|e| format!("{}: {e}", rows.display()))?;
        let rows_arg = rows.display().to_string();
        if rows_arg.contains(char::is_whitespace) {
            return Err(format!("rows path {rows_arg:?} contains white space"));
        }
        let semi = format!(
            "enable=on,target=native,arg=glance,arg=rows={}",
            rows_arg.replace(',', ",,")
        );
        let log = work.join("defmt.bin");
        let log_arg = format!("file:{}", log.display());
        if log_arg.contains(char::is_whitespace) || log_arg.contains(',') {
            return Err(format!(
                "log path {log_arg:?} contains white space or a comma"
            ));
        }
        let mut child = Command::new("qemu-system-arm")
            .args(["-machine", "mps2-an386", "-cpu", "cortex-m4"])
            .args(["-display", "none", "-monitor", "none"])
            .args(["-serial", "pty", "-serial", &log_arg])
            .args(["-semihosting-config", &semi])
            .arg("-kernel")
            .arg(elf)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("cannot start qemu-system-arm: {e}"))?;
        let stdout = child.stdout.take().ok_or("no QEMU stdout")?;
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut r = BufReader::new(stdout);
            let mut line = String::new();
            while r.read_line(&mut line).is_ok_and(|n| n > 0) {
                if let Some(rest) = line.trim().strip_prefix("char device redirected to ") {
                    if let Some(p) = rest.split_whitespace().next() {
                        let _ = tx.send(p.to_string());
                    }
                }
                line.clear();
            }
        });
        let deadline = Instant::now() + Duration::from_secs(10);
        let pty = loop {
            if let Ok(p) = rx.recv_timeout(Duration::from_millis(100)) {
                break p;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                return Err("QEMU did not name its pty within 10 s".into());
            }
        };
        Ok(Self {
            child,
            pty,
            rows,
            log,
            log_read: 0,
        })
    }

    /// The defmt bytes the board wrote on UART1 since the last call (none
    /// when the file cannot be read yet).
    pub fn new_log_bytes(&mut self) -> Vec<u8> {
        use std::io::{Read, Seek, SeekFrom};
        let mut out = Vec::new();
        if let Ok(mut f) = std::fs::File::open(&self.log) {
            if f.seek(SeekFrom::Start(self.log_read)).is_ok() && f.read_to_end(&mut out).is_ok() {
                self.log_read += out.len() as u64;
            }
        }
        out
    }

    /// Show `frame` to the board's camera for the next capture. The file is
    /// overwritten in place (the board keeps it open; a renamed new file
    /// would not be seen); the capture is requested only after this returns.
    pub fn show(&self, frame: &StereoFrame) -> Result<(), String> {
        let mut buf = Vec::with_capacity(frame.height * frame.width * 2);
        for (l, r) in frame.rows() {
            buf.extend_from_slice(l);
            buf.extend_from_slice(r);
        }
        let err = |e: std::io::Error| format!("{}: {e}", self.rows.display());
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open(&self.rows)
            .map_err(err)?;
        use std::io::{Seek, SeekFrom};
        f.seek(SeekFrom::Start(16)).map_err(err)?;
        f.write_all(&buf).map_err(err)?;
        f.sync_data().map_err(err)
    }
}

impl Drop for QemuBoard {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
