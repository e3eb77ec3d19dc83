//! Clean shutdown: SIGINT and SIGTERM set a flag that service loops poll; work in flight is
//! finished or handed back before they return.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// A shared stop flag. [`Shutdown::on_signals`] sets it on SIGINT/SIGTERM; in the embedded stack
/// one flag stops every service of the process.
#[derive(Debug, Clone, Default)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    pub fn new() -> Self {
        Self::default()
    }

    /// A flag that SIGINT and SIGTERM set.
    pub fn on_signals() -> std::io::Result<Self> {
        let s = Self::new();
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(signal, s.0.clone())?;
        }
        Ok(s)
    }

    pub fn request(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    pub fn requested(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }

    /// Sleeps up to `d`, waking early when shutdown is requested; true if it was.
    pub fn sleep(&self, d: Duration) -> bool {
        let step = Duration::from_millis(20);
        let mut left = d;
        while !self.requested() && !left.is_zero() {
            let s = step.min(left);
            std::thread::sleep(s);
            left -= s;
        }
        self.requested()
    }
}
