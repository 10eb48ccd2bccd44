//! glance wire protocol (skeleton; filled in by the protocol issue).
#![no_std]
#![forbid(unsafe_code)]

/// Protocol version spoken by this crate.
pub const PROTOCOL_VERSION: u16 = 1;
