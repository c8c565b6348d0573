//! Logging that can neither panic nor block the service. Each log line goes into a bounded
//! queue that one thread writes to stderr; when the reader stalls (a full pipe) the queue
//! fills and further lines are dropped and counted, and write errors (a closed pipe, a full
//! disk) are ignored. Before, a broken stderr panicked every thread that logged.

use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};
use std::time::{Duration, Instant};

/// Lines waiting for the writer thread before new ones are dropped.
const QUEUE_LINES: usize = 4096;

#[derive(Default)]
struct Counters {
    queued: AtomicUsize,
    dropped: AtomicU64,
}

/// The `MakeWriter` of the log: one [`Line`] per event.
#[derive(Clone)]
pub struct LossyStderr {
    tx: SyncSender<Vec<u8>>,
    counters: Arc<Counters>,
}

/// One log line, queued when dropped.
pub struct Line {
    buf: Vec<u8>,
    sink: LossyStderr,
}

impl Write for Line {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.buf.extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Drop for Line {
    fn drop(&mut self) {
        if self.buf.is_empty() {
            return;
        }
        let c = &self.sink.counters;
        c.queued.fetch_add(1, Ordering::Relaxed);
        match self.sink.tx.try_send(std::mem::take(&mut self.buf)) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                c.queued.fetch_sub(1, Ordering::Relaxed);
                c.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for LossyStderr {
    type Writer = Line;
    fn make_writer(&'a self) -> Line {
        Line {
            buf: Vec::new(),
            sink: self.clone(),
        }
    }
}

/// Waits (up to a second) for queued lines to be written when the process ends.
pub struct FlushOnDrop(Arc<Counters>);

impl Drop for FlushOnDrop {
    fn drop(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(1);
        while self.0.queued.load(Ordering::Relaxed) > 0 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// A writer to stderr that never blocks its callers, and the thread that drains it.
pub fn lossy_stderr() -> (LossyStderr, FlushOnDrop) {
    let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<u8>>(QUEUE_LINES);
    let counters = Arc::new(Counters::default());
    let c = counters.clone();
    let spawned = std::thread::Builder::new()
        .name("calib-log".into())
        .spawn(move || {
            let mut reported = 0;
            for line in rx {
                let mut err = std::io::stderr().lock();
                let dropped = c.dropped.load(Ordering::Relaxed);
                if dropped > reported {
                    let _ = writeln!(
                        err,
                        "[calib] {} log lines were dropped: stderr was not read fast enough",
                        dropped - reported
                    );
                    reported = dropped;
                }
                let _ = err.write_all(&line);
                c.queued.fetch_sub(1, Ordering::Relaxed);
            }
        });
    if spawned.is_err() {
        // Without the thread every line counts as dropped; logging still never blocks.
        counters.dropped.fetch_add(1, Ordering::Relaxed);
    }
    (
        LossyStderr {
            tx,
            counters: counters.clone(),
        },
        FlushOnDrop(counters),
    )
}
