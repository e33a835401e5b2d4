//! Resident memory of the process, for the statistics line (Linux `/proc/self/status`;
//! elsewhere every figure is absent).
//!
//! `RssAnon` is the memory the renderer itself holds (heap, stacks); the process's total
//! RSS adds the pages of the executable and shared libraries it has touched, which do not
//! depend on the scene. A background thread samples `RssAnon` every 5 ms between `start`
//! and `stop`, so a phase's peak is seen even though the kernel keeps no per-field peak.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// One field of `/proc/self/status`, in kB.
pub fn status_kb(field: &str) -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    text.lines().find_map(|line| {
        let rest = line.strip_prefix(field)?.strip_prefix(':')?;
        rest.trim().trim_end_matches("kB").trim().parse().ok()
    })
}

/// Samples the peak of `RssAnon` while alive.
pub struct PeakSampler {
    peak: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl PeakSampler {
    /// Starts sampling (a no-op where `/proc` is missing).
    pub fn start() -> Self {
        let first = status_kb("RssAnon");
        let peak = Arc::new(AtomicU64::new(first.unwrap_or(0)));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = first.and_then(|_| {
            let (peak, stop) = (Arc::clone(&peak), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("brume-memory".into())
                .spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        if let Some(kb) = status_kb("RssAnon") {
                            peak.fetch_max(kb, Ordering::Relaxed);
                        }
                        std::thread::sleep(Duration::from_millis(5));
                    }
                })
                .ok()
        });
        PeakSampler { peak, stop, thread }
    }

    /// Stops sampling; the peak `RssAnon` seen, in kB (`None` without `/proc`).
    pub fn stop(mut self) -> Option<u64> {
        self.stop.store(true, Ordering::Relaxed);
        let thread = self.thread.take()?;
        let _ = thread.join();
        let last = status_kb("RssAnon").unwrap_or(0);
        Some(self.peak.load(Ordering::Relaxed).max(last))
    }
}
