//! Ctrl-C (SIGINT) and SIGTERM set a flag the daemon polls, so it can
//! finish the frame it is reading, print its final status and exit cleanly
//! (`signal-hook`: the handler only stores to the flag).

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, OnceLock};

use signal_hook::consts::{SIGINT, SIGTERM};

static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();

/// Install the handlers (idempotent) and return a flag that becomes true on
/// the first SIGINT or SIGTERM. A handler that cannot be installed is
/// reported on stderr; the daemon then stops only by itself.
pub fn install() -> Arc<AtomicBool> {
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        for signal in [SIGINT, SIGTERM] {
            if let Err(e) = signal_hook::flag::register(signal, flag.clone()) {
                eprintln!("glance: cannot catch signal {signal}: {e}");
            }
        }
        flag
    })
    .clone()
}
