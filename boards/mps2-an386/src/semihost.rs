//! Semihosting: the board's command line and the camera-row file.
//!
//! QEMU passes `-semihosting-config enable=on,target=native,arg=A,arg=B`
//! to the guest as the command line `A B` (`SYS_GET_CMDLINE`). The board
//! reads `key=value` words from it (see `main.rs`). Files are read with
//! `SYS_OPEN`/`SYS_READ`/`SYS_SEEK`, which QEMU serves from the host file
//! system at well over 100 MB/s, so a 320×240 stereo frame arrives in
//! about a millisecond of host time (and one guest instruction per call
//! under `-icount`).

use cortex_m_semihosting::{nr, syscall, syscall1};

/// Longest command line kept, in bytes.
pub const CMDLINE_CAP: usize = 1024;

/// The semihosting command line.
pub struct Cmdline {
    buf: [u8; CMDLINE_CAP],
    len: usize,
    /// False when the debugger refused (for example a command line longer
    /// than [`CMDLINE_CAP`]).
    pub ok: bool,
}

impl Cmdline {
    /// Ask the debugger (QEMU) for the command line; empty if it has none.
    pub fn get() -> Self {
        let mut c = Cmdline {
            buf: [0; CMDLINE_CAP],
            len: 0,
            ok: false,
        };
        let mut block = [c.buf.as_mut_ptr() as usize, CMDLINE_CAP - 1];
        // SAFETY: SYS_GET_CMDLINE writes at most block[1] bytes (plus a NUL)
        // into block[0] and updates block[1] to the length written.
        let r = unsafe { syscall1(nr::GET_CMDLINE, block.as_mut_ptr() as usize) };
        if r == 0 {
            c.len = block[1].min(CMDLINE_CAP - 1);
            c.ok = true;
        }
        c
    }

    /// The command line's words.
    pub fn words(&self) -> impl Iterator<Item = &str> {
        let s = core::str::from_utf8(self.buf.get(..self.len).unwrap_or(&[])).unwrap_or("");
        s.split_ascii_whitespace()
    }

    /// The value of the first word `key=value`.
    pub fn value(&self, key: &str) -> Option<&str> {
        self.words().find_map(|w| {
            let (k, v) = w.split_once('=')?;
            (k == key).then_some(v)
        })
    }

    /// Whether the word `flag` is present.
    pub fn has(&self, flag: &str) -> bool {
        self.words().any(|w| w == flag)
    }
}

/// Errors of host file access.
#[derive(Clone, Copy, Debug, PartialEq, Eq, defmt::Format)]
pub enum FileError {
    /// The path is longer than [`PATH_CAP`] bytes.
    PathTooLong,
    /// The host could not open the file.
    Open,
    /// A read returned fewer bytes than asked (end of file or error).
    Short,
    /// Seeking failed.
    Seek,
}

/// Longest path accepted, in bytes.
pub const PATH_CAP: usize = 512;

/// A file on the host, opened read-only in binary mode.
pub struct HostFile {
    fd: usize,
}

impl HostFile {
    /// Open `path` on the host.
    pub fn open(path: &str) -> Result<Self, FileError> {
        let mut z = [0u8; PATH_CAP + 1];
        let dst = z.get_mut(..path.len()).ok_or(FileError::PathTooLong)?;
        dst.copy_from_slice(path.as_bytes());
        // SAFETY: `z` is NUL-terminated and outlives the call.
        let fd = unsafe { syscall!(OPEN, z.as_ptr(), nr::open::R_BINARY, path.len()) };
        if fd == usize::MAX {
            return Err(FileError::Open);
        }
        Ok(HostFile { fd })
    }

    /// Fill `buf` completely from the current position.
    pub fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), FileError> {
        // SAFETY: the host writes at most `buf.len()` bytes into `buf`;
        // the call returns how many bytes were *not* read.
        let left = unsafe { syscall!(READ, self.fd, buf.as_mut_ptr(), buf.len()) };
        if left == 0 {
            Ok(())
        } else {
            Err(FileError::Short)
        }
    }

    /// Move to byte `pos` from the start.
    pub fn seek(&mut self, pos: usize) -> Result<(), FileError> {
        // SAFETY: plain call with integer arguments.
        let r = unsafe { syscall!(SEEK, self.fd, pos) };
        if r == 0 {
            Ok(())
        } else {
            Err(FileError::Seek)
        }
    }
}

impl Drop for HostFile {
    fn drop(&mut self) {
        // SAFETY: closes the descriptor this value owns.
        unsafe {
            syscall!(CLOSE, self.fd);
        }
    }
}
