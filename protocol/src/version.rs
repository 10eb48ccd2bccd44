//! The version handshake: the host accepts a board only if it speaks
//! exactly [`PROTOCOL_VERSION`]. The board states its version as the first
//! field of `Hello`; the frame decoder checks it before anything else.

use core::fmt;

use crate::PROTOCOL_VERSION;

/// The board speaks another protocol version than this crate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct VersionMismatch {
    /// The version this side (the host) speaks: [`PROTOCOL_VERSION`].
    pub host: u16,
    /// The version the board announced in its `Hello`.
    pub board: u16,
}

impl fmt::Display for VersionMismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "incompatible glance protocol: host speaks version {}, board speaks version {}",
            self.host, self.board
        )
    }
}

#[cfg(feature = "std")]
impl std::error::Error for VersionMismatch {}

/// `Ok` if a board announcing protocol version `board` can be talked to.
///
/// ```
/// use glance_protocol::{check_version, PROTOCOL_VERSION};
/// assert!(check_version(PROTOCOL_VERSION).is_ok());
/// let e = check_version(PROTOCOL_VERSION + 1).unwrap_err();
/// assert_eq!(e.board, PROTOCOL_VERSION + 1);
/// ```
pub fn check_version(board: u16) -> Result<(), VersionMismatch> {
    if board == PROTOCOL_VERSION {
        Ok(())
    } else {
        Err(VersionMismatch {
            host: PROTOCOL_VERSION,
            board,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    extern crate std;
    use std::string::ToString;

    #[test]
    fn mismatch_names_both_versions() {
        let e = check_version(PROTOCOL_VERSION.wrapping_add(7)).unwrap_err();
        let text = e.to_string();
        assert!(text.contains(&std::format!("host speaks version {PROTOCOL_VERSION}")));
        assert!(text.contains(&std::format!(
            "board speaks version {}",
            PROTOCOL_VERSION.wrapping_add(7)
        )));
        assert_eq!(check_version(PROTOCOL_VERSION), Ok(()));
    }
}
