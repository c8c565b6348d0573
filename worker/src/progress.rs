//! How a running method talks to the outside: progress reports through a small [`Observer`]
//! trait and a [`CancelFlag`] it checks between units of work (a generation, an iteration).

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

/// One progress report: how far, in which phase, and metrics such as the best fitness so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
pub struct Progress {
    /// 0..=1.
    pub fraction: f64,
    pub phase: String,
    pub message: String,
    pub metrics: BTreeMap<String, f64>,
}

/// Receives progress. Implementations must be cheap: they are called from compute threads.
pub trait Observer: Send + Sync {
    fn observe(&self, progress: &Progress);
}

/// An observer that drops everything (tests, benchmarks).
pub struct Silent;
impl Observer for Silent {
    fn observe(&self, _: &Progress) {}
}

/// One stage of a method that runs others in turn: forwards their reports to `parent` with
/// the fraction mapped into [offset, offset + share] and the message prefixed (e.g. "fold 2
/// of 5: ").
pub struct Stage<'a> {
    pub parent: &'a dyn Observer,
    pub offset: f64,
    pub share: f64,
    pub prefix: String,
}

impl Observer for Stage<'_> {
    fn observe(&self, p: &Progress) {
        self.parent.observe(&Progress {
            fraction: self.offset + self.share * p.fraction,
            phase: p.phase.clone(),
            message: format!("{}{}", self.prefix, p.message),
            metrics: p.metrics.clone(),
        });
    }
}

/// Raised from outside (a cancel request, shutdown, a lost lease); checked by the method.
#[derive(Debug, Clone, Default)]
pub struct CancelFlag(Arc<AtomicBool>);

impl CancelFlag {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// The method stopped because its cancel flag was raised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cancelled")]
pub struct Cancelled;

/// What a method gets to report and to check for cancellation. Reports are throttled to
/// [`Ctx::MIN_INTERVAL`] unless the phase changes, so methods may report every iteration.
pub struct Ctx<'a> {
    observer: &'a dyn Observer,
    cancel: CancelFlag,
    last: Mutex<Option<(Instant, String)>>,
    deadline: Option<Instant>,
}

impl<'a> Ctx<'a> {
    /// At most this often per phase (a few times a second, as the service promises).
    pub const MIN_INTERVAL: Duration = Duration::from_millis(200);

    pub fn new(observer: &'a dyn Observer, cancel: CancelFlag) -> Self {
        Ctx {
            observer,
            cancel,
            last: Mutex::new(None),
            deadline: None,
        }
    }

    /// The wall-clock limit of the job: past it [`Ctx::time_up`] is true. A method that
    /// keeps a best result so far (sr, ivs, optimize) stops at its next unit of work and
    /// returns it; the caller raises the cancel flag if a method does not stop soon after.
    pub fn with_deadline(mut self, deadline: Instant) -> Self {
        self.deadline = Some(deadline);
        self
    }

    /// A context reporting to another observer, with the same cancel flag and deadline (a
    /// stage of a method that reports its own progress).
    pub fn with_observer<'b>(&self, observer: &'b dyn Observer) -> Ctx<'b> {
        Ctx {
            observer,
            cancel: self.cancel.clone(),
            last: Mutex::new(None),
            deadline: self.deadline,
        }
    }

    /// The observer this context reports to (for a [`Stage`] of it).
    pub fn observer(&self) -> &'a dyn Observer {
        self.observer
    }

    /// Whether the job's wall-clock limit has passed.
    pub fn time_up(&self) -> bool {
        self.deadline.is_some_and(|d| Instant::now() >= d)
    }

    /// `Err(Cancelled)` once the flag is raised; call between units of work.
    pub fn check(&self) -> Result<(), Cancelled> {
        if self.cancel.is_cancelled() {
            Err(Cancelled)
        } else {
            Ok(())
        }
    }

    pub fn is_cancelled(&self) -> bool {
        self.cancel.is_cancelled()
    }

    pub fn cancel_flag(&self) -> &CancelFlag {
        &self.cancel
    }

    /// Reports progress, dropping it if the same phase reported less than MIN_INTERVAL ago.
    pub fn report(
        &self,
        fraction: f64,
        phase: &str,
        message: impl FnOnce() -> String,
        metrics: &[(&str, f64)],
    ) {
        let now = Instant::now();
        {
            let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
            if let Some((at, p)) = last.as_ref()
                && p == phase
                && now.duration_since(*at) < Self::MIN_INTERVAL
                && fraction < 1.0
            {
                return;
            }
            *last = Some((now, phase.to_string()));
        }
        self.emit(fraction, phase, message(), metrics);
    }

    /// Reports unconditionally (phase ends, final figures).
    pub fn report_now(
        &self,
        fraction: f64,
        phase: &str,
        message: impl Into<String>,
        metrics: &[(&str, f64)],
    ) {
        *self.last.lock().unwrap_or_else(|e| e.into_inner()) =
            Some((Instant::now(), phase.to_string()));
        self.emit(fraction, phase, message.into(), metrics);
    }

    fn emit(&self, fraction: f64, phase: &str, message: String, metrics: &[(&str, f64)]) {
        let p = Progress {
            fraction: fraction.clamp(0.0, 1.0),
            phase: phase.to_string(),
            message,
            metrics: metrics
                .iter()
                .filter(|(_, v)| v.is_finite())
                .map(|(k, v)| (k.to_string(), *v))
                .collect(),
        };
        self.observer.observe(&p);
    }
}

/// A recording observer for tests.
#[derive(Default)]
pub struct Recorder(pub Mutex<Vec<Progress>>);
impl Observer for Recorder {
    fn observe(&self, progress: &Progress) {
        self.0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(progress.clone());
    }
}
