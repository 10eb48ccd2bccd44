//! The emulated camera controller: stereo rows from a host file.
//!
//! QEMU's UART moves only about 20 KB/s, far too slow for camera data, so
//! the mps2-an386 board reads image rows through semihosting from a *rows
//! file* whose path the host gives on the command line (`rows=PATH`).
//!
//! Row file format (all integers little-endian):
//!
//! | offset | size | field                                         |
//! |--------|------|-----------------------------------------------|
//! | 0      | 8    | magic `b"GLROWS\0\x01"` (format version 1)    |
//! | 8      | 2    | `width` W, pixels per row of one camera       |
//! | 10     | 2    | `height` H, rows per frame                    |
//! | 12     | 4    | `frames`, number of stereo frames that follow |
//! | 16     | ...  | `frames` × H rows, top row (`v = 0`) first; each row is `[left W bytes | right W bytes]`, 8-bit grey, `u = 0` first |
//!
//! Frame `k` starts at byte `16 + k·H·2W`. Each capture reads the next
//! frame, wrapping to frame 0 after the last.

use crate::semihost::{FileError, HostFile};

/// Size of the row file header in bytes.
pub const HEADER_LEN: usize = 16;
/// The row file magic (format version 1).
pub const MAGIC: [u8; 8] = *b"GLROWS\0\x01";

/// Errors of the row source.
#[derive(Clone, Copy, Debug, PartialEq, Eq, defmt::Format)]
pub enum RowsError {
    /// No `rows=PATH` on the command line.
    NoPath,
    /// Host file access failed.
    File(FileError),
    /// The header's magic is wrong.
    BadMagic,
    /// The file's row width or height differs from the board's.
    Geometry { width: u16, height: u16 },
    /// The file holds no frame.
    Empty,
}

impl From<FileError> for RowsError {
    fn from(e: FileError) -> Self {
        RowsError::File(e)
    }
}

/// A row file opened for a board with `W`-pixel rows.
pub struct RowSource<const W: usize> {
    file: HostFile,
    height: u16,
    frames: u32,
    next_frame: u32,
    next_row: u16,
}

impl<const W: usize> RowSource<W> {
    /// Open and check the row file at `path`; its rows must be `W` pixels
    /// wide and, when `height` is `Some`, that many rows high.
    pub fn open(path: &str, height: Option<u16>) -> Result<Self, RowsError> {
        let mut file = HostFile::open(path)?;
        let mut h = [0u8; HEADER_LEN];
        file.read_exact(&mut h)?;
        if h[..8] != MAGIC {
            return Err(RowsError::BadMagic);
        }
        let width = u16::from_le_bytes([h[8], h[9]]);
        let rows = u16::from_le_bytes([h[10], h[11]]);
        let frames = u32::from_le_bytes([h[12], h[13], h[14], h[15]]);
        if usize::from(width) != W || height.is_some_and(|want| want != rows) || rows == 0 {
            return Err(RowsError::Geometry {
                width,
                height: rows,
            });
        }
        if frames == 0 {
            return Err(RowsError::Empty);
        }
        Ok(RowSource {
            file,
            height: rows,
            frames,
            next_frame: 0,
            next_row: 0,
        })
    }

    /// Rows per frame.
    pub fn height(&self) -> u16 {
        self.height
    }

    /// Frames in the file.
    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// Position at the start of the next frame (wrapping after the last)
    /// and return its index in the file.
    pub fn start_frame(&mut self) -> Result<u32, RowsError> {
        let k = self.next_frame;
        let frame_bytes = usize::from(self.height) * 2 * W;
        let pos = (k as usize)
            .checked_mul(frame_bytes)
            .and_then(|p| p.checked_add(HEADER_LEN))
            .ok_or(RowsError::File(FileError::Seek))?;
        self.file.seek(pos)?;
        self.next_frame = if k + 1 >= self.frames { 0 } else { k + 1 };
        self.next_row = 0;
        Ok(k)
    }

    /// Read the next row of the current frame into `left` and `right`;
    /// `None` after the frame's last row.
    pub fn next_row(
        &mut self,
        left: &mut [u8; W],
        right: &mut [u8; W],
    ) -> Result<Option<u16>, RowsError> {
        if self.next_row >= self.height {
            return Ok(None);
        }
        self.file.read_exact(left)?;
        self.file.read_exact(right)?;
        let v = self.next_row;
        self.next_row += 1;
        Ok(Some(v))
    }
}
