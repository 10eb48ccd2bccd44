//! A pseudo-terminal pair: the simulated board holds the master side, the
//! host opens the slave side's path with `serialport` as if it were a
//! USB serial port.
//!
//! This is the one place of the host crate that calls the C library
//! directly (`openpty`, `fcntl`, `poll`), hence the local `allow(unsafe_code)`. Every
//! unsafe block passes only pointers to live, correctly sized locals and
//! takes ownership of the file descriptors the call returns exactly once.

#![allow(unsafe_code)]

use std::ffi::CStr;
use std::fs::File;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::PathBuf;
use std::time::Duration;

/// One pseudo-terminal pair in raw mode.
#[derive(Debug)]
pub struct Pty {
    /// The board's end.
    pub master: File,
    /// The slave end kept open by the board, so that the terminal stays up
    /// (and reads on the master do not fail) while no host has it open.
    _slave: OwnedFd,
    /// Path of the slave device (`/dev/pts/N`), what the host opens.
    pub slave_path: PathBuf,
}

impl Pty {
    /// Open a new pair, both ends raw (no echo, no line discipline), so
    /// that bytes pass unchanged before and after the host configures it.
    pub fn open() -> io::Result<Self> {
        let mut master: libc::c_int = -1;
        let mut slave: libc::c_int = -1;
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: a zeroed termios is a valid value for cfmakeraw to fill.
        let mut tio: libc::termios = unsafe { std::mem::zeroed() };
        // SAFETY: `tio` is a live termios.
        unsafe { libc::cfmakeraw(&mut tio) };
        tio.c_cflag |= libc::CREAD | libc::CLOCAL;
        // SAFETY: all pointers point to live locals; `name` has room for
        // any pts path (the kernel's are < 20 bytes).
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                name.as_mut_ptr(),
                &tio,
                std::ptr::null(),
            )
        };
        if rc != 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: openpty succeeded, so both are open descriptors we own.
        let (master, slave) =
            unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
        // Not inherited by child processes (openpty does not set
        // close-on-exec): a child holding the master would keep the
        // terminal up after the board closes it, so the host would never
        // see its cable pulled.
        for fd in [master.as_raw_fd(), slave.as_raw_fd()] {
            // SAFETY: fcntl on a descriptor owned above, with an int flag.
            let rc = unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) };
            if rc != 0 {
                return Err(io::Error::last_os_error());
            }
        }
        // SAFETY: openpty wrote a NUL-terminated path into `name`.
        let path = unsafe { CStr::from_ptr(name.as_ptr()) }
            .to_string_lossy()
            .into_owned();
        Ok(Self {
            master: File::from(master),
            _slave: slave,
            slave_path: PathBuf::from(path),
        })
    }

    /// Wait up to `timeout` for the master to become readable; `true` if it
    /// has bytes (or an error condition a read will report).
    pub fn wait_readable(&self, timeout: Duration) -> io::Result<bool> {
        let mut fds = libc::pollfd {
            fd: self.master.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = timeout.as_millis().min(i32::MAX as u128) as libc::c_int;
        // SAFETY: one live pollfd.
        let rc = unsafe { libc::poll(&mut fds, 1, ms) };
        match rc {
            n if n < 0 => {
                let e = io::Error::last_os_error();
                if e.kind() == io::ErrorKind::Interrupted {
                    Ok(false)
                } else {
                    Err(e)
                }
            }
            0 => Ok(false),
            _ => Ok(true),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    /// Child processes do not inherit the pair (a child holding the
    /// master kept a pulled cable plugged in; the soak found it).
    #[test]
    fn the_pair_is_closed_on_exec() {
        let pty = Pty::open().unwrap();
        for fd in [pty.master.as_raw_fd(), pty._slave.as_raw_fd()] {
            // SAFETY: fcntl F_GETFD on a live descriptor.
            let flags = unsafe { libc::fcntl(fd, libc::F_GETFD) };
            assert!(flags >= 0 && flags & libc::FD_CLOEXEC != 0, "{flags}");
        }
    }

    #[test]
    fn bytes_pass_both_ways_unchanged() {
        let mut pty = Pty::open().unwrap();
        let mut host = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&pty.slave_path)
            .unwrap();
        // Bytes a line discipline would mangle: CR, LF, ^C, ^D, 0x00, 0xff.
        let data = [b'\r', b'\n', 3, 4, 0, 0xff, 0x11, 0x13];
        host.write_all(&data).unwrap();
        assert!(pty.wait_readable(Duration::from_secs(2)).unwrap());
        let mut got = [0u8; 8];
        pty.master.read_exact(&mut got).unwrap();
        assert_eq!(got, data);
        pty.master.write_all(&data).unwrap();
        let mut back = [0u8; 8];
        host.read_exact(&mut back).unwrap();
        assert_eq!(back, data, "no echo, no translation");
    }
}
