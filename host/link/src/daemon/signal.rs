//! Ctrl-C (SIGINT) and SIGTERM set a flag the daemon polls, so it can
//! finish the frame it is reading, print its final status and exit cleanly.
//!
//! A libc signal handler is the only way to catch a signal without another
//! dependency, hence the local `allow(unsafe_code)`: the handler only
//! stores to a static atomic (async-signal-safe).

#![allow(unsafe_code)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::sync::OnceLock;

static FLAG: AtomicBool = AtomicBool::new(false);
static SHARED: OnceLock<Arc<AtomicBool>> = OnceLock::new();

extern "C" fn on_signal(_: libc::c_int) {
    FLAG.store(true, Ordering::SeqCst);
}

/// Install the handlers (idempotent) and return a flag that becomes true on
/// the first SIGINT or SIGTERM. The flag is polled by a helper thread that
/// mirrors the static into the shared `Arc`.
pub fn install() -> Arc<AtomicBool> {
    SHARED
        .get_or_init(|| {
            let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            // SAFETY: installing a handler that only touches an atomic.
            unsafe {
                libc::signal(libc::SIGINT, handler);
                libc::signal(libc::SIGTERM, handler);
            }
            let shared = Arc::new(AtomicBool::new(false));
            let mirror = shared.clone();
            std::thread::Builder::new()
                .name("signal-mirror".into())
                .spawn(move || loop {
                    if FLAG.load(Ordering::SeqCst) {
                        mirror.store(true, Ordering::SeqCst);
                        return;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(20));
                })
                .ok();
            shared
        })
        .clone()
}
