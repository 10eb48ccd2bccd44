//! The ARM firmware in QEMU (`mps2-an386`, Cortex-M4F) as the demo's
//! board: UART0 on a pseudo-terminal (the link), UART1 into a file (the
//! board's defmt stream), camera rows from a [row file](super::rows) read
//! through semihosting, each capture reading the next frame, wrapping.
//!
//! To drive QEMU in a closed loop the host rewrites the frame of the row
//! file with the current view before each capture, so the frame the board
//! reads next shows what the robot sees now.

use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use super::launch::{Echo, QemuProcess, QemuRun};
use super::rows;
use crate::camera::StereoFrame;

/// A running QEMU board; QEMU is stopped on drop.
pub struct QemuBoard {
    process: QemuProcess,
    /// The pty of UART0.
    pub pty: String,
    /// The rows file.
    pub rows: PathBuf,
    /// Where QEMU writes UART1, the board's defmt log stream.
    pub log: PathBuf,
    log_read: u64,
}

impl QemuBoard {
    /// Start QEMU with `elf`, its camera showing `frame`. The row file
    /// and the log are kept in `work`.
    pub fn start(elf: &Path, work: &Path, frame: &StereoFrame) -> Result<Self, String> {
        std::fs::create_dir_all(work).map_err(|e| format!("{}: {e}", work.display()))?;
        let rows = work.join("camera.rows");
        rows::write(
            &rows,
            frame.width,
            frame.height,
            &[(&frame.left, &frame.right)],
        )?;
        let log = work.join("defmt.bin");
        let run = QemuRun::mps2(
            elf,
            Some(log.clone()),
            vec![format!("rows={}", rows.display())],
        );
        let mut command = run.command()?;
        command.stderr(Stdio::null());
        let process = QemuProcess::spawn_command(command, Echo::Drop, Duration::from_secs(10))?;
        Ok(Self {
            pty: process.pty.clone(),
            process,
            rows,
            log,
            log_read: 0,
        })
    }

    /// The defmt bytes the board wrote on UART1 since the last call (none
    /// when the file cannot be read yet).
    pub fn new_log_bytes(&mut self) -> Vec<u8> {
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
        let buf = rows::frame_bytes(frame.width, frame.height, &[(&frame.left, &frame.right)])?;
        let err = |e: std::io::Error| format!("{}: {e}", self.rows.display());
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open(&self.rows)
            .map_err(err)?;
        f.seek(SeekFrom::Start(rows::HEADER_LEN)).map_err(err)?;
        f.write_all(&buf).map_err(err)?;
        f.sync_data().map_err(err)
    }

    /// Whether QEMU is still running.
    pub fn running(&mut self) -> bool {
        self.process.running()
    }
}
