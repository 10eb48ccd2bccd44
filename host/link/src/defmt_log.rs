//! The board's defmt log, decoded with the board ELF's defmt table
//! (`defmt-decoder`, as `cargo xtask qemu` and the QEMU tests do).
//!
//! Owns the decoding of the raw defmt byte stream a board sends, either in
//! `Log` frames on the protocol link ([`crate::link::Link`]) or on a
//! separate channel (the QEMU board's UART1, `glance_sim::qemu`).
//! Bytes arrive in arbitrary chunks: a defmt frame split between two
//! chunks is decoded when its end arrives. With the `rzcobs` encoding
//! (what defmt uses by default) every frame ends at a `0x00` byte, so one
//! frame that does not decode is counted and the stream resynchronises at
//! the next delimiter; with the `raw` encoding a malformed frame loses
//! the rest of the bytes received so far (counted as one).

use defmt_decoder::{DecodeError, Encoding, Table};

/// A defmt stream decoder for one board ELF.
pub struct DefmtLog {
    table: Table,
    pending: Vec<u8>,
}

/// Most bytes kept while waiting for the end of a defmt frame; longer
/// (garbage without a delimiter) is counted as one undecodable frame.
const MAX_PENDING: usize = 4096;

/// What [`DefmtLog::feed`] decoded.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Decoded {
    /// One `LEVEL message` line per decoded defmt frame.
    pub lines: Vec<String>,
    /// Frames that did not decode.
    pub undecodable: u64,
}

impl DefmtLog {
    /// The decoder for the board ELF at `path`; an error names the file and
    /// says what is wrong (unreadable, no defmt table, another defmt
    /// version).
    pub fn from_elf(path: &std::path::Path) -> Result<Self, String> {
        let bytes = std::fs::read(path).map_err(|e| format!("--elf {}: {e}", path.display()))?;
        Self::from_elf_bytes(&bytes).map_err(|e| format!("--elf {}: {e}", path.display()))
    }

    /// The decoder for an ELF image in memory.
    pub fn from_elf_bytes(elf: &[u8]) -> Result<Self, String> {
        let table = Table::parse(elf)
            .map_err(|e| format!("defmt table: {e}"))?
            .ok_or("the ELF has no defmt table")?;
        Ok(Self {
            table,
            pending: Vec::new(),
        })
    }

    /// Feed received defmt bytes (any chunking); returns the frames they
    /// completed.
    pub fn feed(&mut self, bytes: &[u8]) -> Decoded {
        self.pending.extend_from_slice(bytes);
        let mut out = Decoded::default();
        match self.table.encoding() {
            Encoding::Rzcobs => {
                while let Some(end) = self.pending.iter().position(|&b| b == 0) {
                    let frame: Vec<u8> = self.pending.drain(..=end).collect();
                    if frame.len() == 1 {
                        continue; // an empty frame: a lone delimiter
                    }
                    let mut dec = self.table.new_stream_decoder();
                    dec.received(&frame);
                    match dec.decode() {
                        Ok(f) => out.lines.push(line(&f)),
                        Err(_) => out.undecodable += 1,
                    }
                }
            }
            Encoding::Raw => loop {
                match self.table.decode(&self.pending) {
                    Ok((f, used)) => {
                        let l = line(&f);
                        out.lines.push(l);
                        self.pending.drain(..used.min(self.pending.len()));
                    }
                    Err(DecodeError::UnexpectedEof) => break,
                    Err(DecodeError::Malformed) => {
                        out.undecodable += 1;
                        self.pending.clear();
                        break;
                    }
                }
            },
            // An encoding this decoder does not know: nothing decodes.
            _ => {
                out.undecodable += 1;
                self.pending.clear();
            }
        }
        if self.pending.len() > MAX_PENDING {
            out.undecodable += 1;
            self.pending.clear();
        }
        out
    }
}

/// `LEVEL message` (`PRINT` for `println!`).
fn line(f: &defmt_decoder::Frame<'_>) -> String {
    format!(
        "{} {}",
        f.level()
            .map(|l| l.as_str().to_uppercase())
            .unwrap_or_else(|| "PRINT".into()),
        f.display_message()
    )
}
