//! Frame-level tests: round trips, golden vectors, corruption, resync.
