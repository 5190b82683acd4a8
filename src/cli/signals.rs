//! SIGINT / SIGTERM for `run`: flags a batch checks between pairs.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// SIGINT / SIGTERM as flags that `run` checks between pairs: a batch stops
/// after the pair it is writing, leaves no temporary file, and exits 130 / 143.
/// A second signal of the same kind ends the process at once. Installed only
/// once the inputs are read (`run`, `run_batch`), so a read that blocks stays killable.
pub struct Signals {
    int: Arc<AtomicBool>,
    term: Arc<AtomicBool>,
}

pub static SIGNALS: std::sync::LazyLock<Signals> = std::sync::LazyLock::new(|| {
    let s = Signals { int: Arc::new(AtomicBool::new(false)), term: Arc::new(AtomicBool::new(false)) };
    for (sig, flag) in [(signal_hook::consts::SIGINT, &s.int), (signal_hook::consts::SIGTERM, &s.term)] {
        // The conditional shutdown runs first: on a second signal the flag is already set.
        let _ = signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, Arc::clone(flag));
        let _ = signal_hook::flag::register(sig, Arc::clone(flag));
    }
    s
});

impl Signals {
    pub fn interrupted(&self) -> bool {
        self.int.load(Ordering::Relaxed) || self.term.load(Ordering::Relaxed)
    }
    pub fn exit_status(&self) -> u8 {
        if self.int.load(Ordering::Relaxed) { 130 } else { 143 }
    }
}
