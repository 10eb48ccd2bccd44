//! glance firmware core (skeleton; filled in by the firmware issue).
#![no_std]
#![forbid(unsafe_code)]
