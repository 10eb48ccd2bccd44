//! The row file the mps2-an386 board reads its camera frames from through
//! semihosting (format of `boards/mps2-an386/src/rows.rs`): the magic
//! [`ROWS_MAGIC`], `u16` width, `u16` height, `u32` frames (little
//! endian), then per frame `height` rows of `[left width | right width]`
//! bytes. Each capture reads the next frame, wrapping.

use std::path::Path;

/// Row file magic (format version 1).
pub const ROWS_MAGIC: [u8; 8] = *b"GLROWS\0\x01";

/// Bytes of the header before the first frame.
pub const HEADER_LEN: u64 = 16;

/// One stereo frame: the left and right images, row-major, `width × height`
/// bytes each.
pub type FramePair<'a> = (&'a [u8], &'a [u8]);

/// The frames' rows interleaved as the board reads them, without the
/// header. Every image must be `width × height` bytes.
pub fn frame_bytes(
    width: usize,
    height: usize,
    frames: &[FramePair<'_>],
) -> Result<Vec<u8>, String> {
    let size = width * height;
    let mut out = Vec::with_capacity(frames.len() * 2 * size);
    for (k, (l, r)) in frames.iter().enumerate() {
        if l.len() != size || r.len() != size {
            return Err(format!(
                "frame {k}: images of {} and {} bytes, not {width}×{height}",
                l.len(),
                r.len()
            ));
        }
        for (lr, rr) in l
            .chunks_exact(width.max(1))
            .zip(r.chunks_exact(width.max(1)))
        {
            out.extend_from_slice(lr);
            out.extend_from_slice(rr);
        }
    }
    Ok(out)
}

/// A whole row file of `frames`, all `width × height`.
pub fn encode(width: usize, height: usize, frames: &[FramePair<'_>]) -> Result<Vec<u8>, String> {
    let w = u16::try_from(width).map_err(|_| format!("width {width} does not fit the row file"))?;
    let h =
        u16::try_from(height).map_err(|_| format!("height {height} does not fit the row file"))?;
    let n = u32::try_from(frames.len()).map_err(|_| "too many frames for the row file")?;
    let mut out = Vec::with_capacity(HEADER_LEN as usize + frames.len() * 2 * width * height);
    out.extend_from_slice(&ROWS_MAGIC);
    out.extend_from_slice(&w.to_le_bytes());
    out.extend_from_slice(&h.to_le_bytes());
    out.extend_from_slice(&n.to_le_bytes());
    out.extend(frame_bytes(width, height, frames)?);
    Ok(out)
}

/// Write a row file of `frames` at `path` (its folder made if needed): a
/// new file renamed over the old one, so a board never reads a half-written
/// one.
pub fn write(
    path: &Path,
    width: usize,
    height: usize,
    frames: &[FramePair<'_>],
) -> Result<(), String> {
    let bytes = encode(width, height, frames)?;
    let err = |e: std::io::Error| format!("{}: {e}", path.display());
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(err)?;
    }
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(err)?;
    std::fs::rename(&tmp, path).map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_interleaved_rows() {
        let (l, r) = ([1u8, 2, 3, 4, 5, 6], [7u8, 8, 9, 10, 11, 12]);
        let b = encode(3, 2, &[(&l, &r)]).unwrap();
        assert_eq!(&b[..8], &ROWS_MAGIC);
        assert_eq!(&b[8..16], &[3, 0, 2, 0, 1, 0, 0, 0]);
        assert_eq!(&b[16..], &[1, 2, 3, 7, 8, 9, 4, 5, 6, 10, 11, 12]);
        assert!(encode(3, 2, &[(&l[..5], &r)]).is_err());
        assert!(encode(70_000, 1, &[]).is_err());
    }
}
