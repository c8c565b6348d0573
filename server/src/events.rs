//! Fan-out of job events to any number of watchers (SSE and gRPC `WatchJob`).
//!
//! Events live in SQLite (`job_events`), written by whichever process runs the job. For each
//! job that has watchers, one feed task here reads new rows and shares them with all of
//! that job's watchers, so 100 watchers cost one query per poll, not 100. An in-process
//! runner pokes the feed after each write so watchers see events at once; events from a
//! separate `calib worker` process wake the feed through the store's change watch
//! (`store::changes`, relayed by `runner::relay_changes`), or arrive within one poll interval
//! when that is off (`--poll-only`).

use std::collections::HashMap;
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use tokio::sync::{Notify, watch};
use tokio_util::sync::CancellationToken;

use crate::store::Store;
use crate::store::jobs::EventRow;

const POLL: Duration = Duration::from_millis(150);

/// All events of one job seen so far, shared by its watchers.
pub struct Feed {
    events: Mutex<Vec<Arc<EventRow>>>,
    len: watch::Sender<usize>,
    poke: Notify,
}

impl Feed {
    /// Events with a sequence number above `after`, in order.
    pub fn after(&self, after: u64) -> Vec<Arc<EventRow>> {
        let ev = self.events.lock().unwrap_or_else(|e| e.into_inner());
        let start = ev.partition_point(|e| e.seq <= after);
        ev[start..].to_vec()
    }

    pub fn subscribe(&self) -> watch::Receiver<usize> {
        self.len.subscribe()
    }

    /// The terminal-state event, once the feed has read it.
    fn terminal(&self) -> Option<Arc<EventRow>> {
        let ev = self.events.lock().unwrap_or_else(|e| e.into_inner());
        ev.last().filter(|e| e.event == "state").cloned()
    }
}

#[derive(Clone)]
pub struct EventHub {
    store: Store,
    feeds: Arc<Mutex<HashMap<String, Weak<Feed>>>>,
    shutdown: CancellationToken,
}

impl EventHub {
    pub fn new(store: Store, shutdown: CancellationToken) -> Self {
        EventHub {
            store,
            feeds: Default::default(),
            shutdown,
        }
    }

    /// The feed of a job, starting its reader task if nobody watches it yet.
    pub fn feed(&self, job_id: &str) -> Arc<Feed> {
        let mut feeds = self.feeds.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(f) = feeds.get(job_id).and_then(Weak::upgrade) {
            return f;
        }
        let (len, _) = watch::channel(0);
        let feed = Arc::new(Feed {
            events: Mutex::new(Vec::new()),
            len,
            poke: Notify::new(),
        });
        feeds.insert(job_id.to_string(), Arc::downgrade(&feed));
        feeds.retain(|_, w| w.strong_count() > 0);
        tokio::spawn(read_feed(
            self.store.clone(),
            job_id.to_string(),
            Arc::downgrade(&feed),
            self.shutdown.clone(),
        ));
        feed
    }

    /// Wakes the job's feed (if anybody watches) after a new event was written.
    pub fn poke(&self, job_id: &str) {
        let feeds = self.feeds.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(f) = feeds.get(job_id).and_then(Weak::upgrade) {
            f.poke.notify_one();
        }
    }

    /// Wakes every feed (their jobs' new events were announced without naming the job).
    pub fn poke_all(&self) {
        let feeds = self.feeds.lock().unwrap_or_else(|e| e.into_inner());
        for f in feeds.values().filter_map(Weak::upgrade) {
            f.poke.notify_one();
        }
    }

    pub fn shutdown(&self) -> &CancellationToken {
        &self.shutdown
    }
}

async fn read_feed(store: Store, job_id: String, feed: Weak<Feed>, shutdown: CancellationToken) {
    let mut last = 0u64;
    loop {
        let Some(f) = feed.upgrade() else { return };
        match store.events_after(&job_id, last).await {
            Ok(rows) if !rows.is_empty() => {
                let terminal = rows.iter().any(|r| r.event == "state");
                last = rows.last().map_or(last, |r| r.seq);
                let n = {
                    let mut ev = f.events.lock().unwrap_or_else(|e| e.into_inner());
                    ev.extend(rows.into_iter().map(Arc::new));
                    ev.len()
                };
                f.len.send_replace(n);
                if terminal {
                    return;
                }
            }
            Ok(_) => {}
            Err(e) => tracing::warn!(job = %job_id, error = %e, "reading job events failed"),
        }
        if Arc::strong_count(&f) <= 1 {
            return; // every watcher left
        }
        tokio::select! {
            _ = f.poke.notified() => {}
            _ = tokio::time::sleep(POLL) => {}
            _ = shutdown.cancelled() => return,
        }
    }
}

/// The events of a job after `after`, live: ends after the terminal-state event (sent again
/// when `after` is at or past it), or when the server shuts down (an open stream must never
/// keep the process alive).
pub fn watch(
    hub: &EventHub,
    job_id: &str,
    after: u64,
) -> impl futures_util::Stream<Item = Arc<EventRow>> + Send + use<> {
    use std::collections::VecDeque;
    let feed = hub.feed(job_id);
    let rx = feed.subscribe();
    let shutdown = hub.shutdown().clone();
    struct St {
        feed: Arc<Feed>,
        rx: watch::Receiver<usize>,
        last: u64,
        buf: VecDeque<Arc<EventRow>>,
        done: bool,
    }
    let st = St {
        feed,
        rx,
        last: after,
        buf: VecDeque::new(),
        done: false,
    };
    let stream = futures_util::stream::unfold(st, |mut st| async move {
        loop {
            if let Some(ev) = st.buf.pop_front() {
                st.last = ev.seq;
                if ev.event == "state" {
                    st.done = true;
                }
                return Some((ev, st));
            }
            if st.done {
                return None;
            }
            st.rx.borrow_and_update();
            let fresh = st.feed.after(st.last);
            if fresh.is_empty() {
                // A watcher that resumes at or past the last event of an ended job (an
                // EventSource reconnecting with the id it saw last) gets the final state again.
                if let Some(end) = st.feed.terminal() {
                    st.buf.push_back(end);
                    continue;
                }
                if st.rx.changed().await.is_err() {
                    return None;
                }
                continue;
            }
            st.buf.extend(fresh);
        }
    });
    futures_util::StreamExt::take_until(stream, shutdown.cancelled_owned())
}
