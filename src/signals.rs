//! Ctrl-C: one process-wide stop flag that every loop polls once per tick.

use std::sync::Arc;
use std::sync::OnceLock;
use std::sync::atomic::AtomicBool;

static STOP: OnceLock<Arc<AtomicBool>> = OnceLock::new();

/// The stop flag, raised by Ctrl-C / SIGTERM (the handler is installed on first use).
pub fn stop_flag() -> Arc<AtomicBool> {
    STOP.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        let f = Arc::clone(&flag);
        if let Err(e) = ctrlc::set_handler(move || {
            f.store(true, std::sync::atomic::Ordering::SeqCst);
        }) {
            tracing::warn!(error = %e, "could not install the Ctrl-C handler");
        }
        flag
    })
    .clone()
}
