//! Uploads stream through an incremental CSV parse on the blocking pool while the bytes
//! arrive: only the parsed values are held, never the whole text, so an upload's peak memory
//! is a small multiple of its values. A semaphore bounds the parses running at once; past it
//! an upload gets 503 with `Retry-After`.

use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use axum::body::Bytes;
use calib_worker::csv::{self, CsvError, Parser};
use calib_worker::meta::DatasetKind;
use calib_worker::table::Table;
use futures_util::{Stream, StreamExt};
use sha2::{Digest, Sha256};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc};

use crate::error::Error;

/// The body of an upload as it arrives, from whichever door.
pub type Chunks<'a> = Pin<Box<dyn Stream<Item = Result<Bytes, Error>> + Send + 'a>>;

/// Limits of uploads (all configurable, see `calib serve --help`).
#[derive(Clone)]
pub struct UploadLimits {
    /// Largest upload in bytes (`--upload-limit`).
    pub max_bytes: usize,
    /// Column count and column-name length (`--max-columns`, `--max-name-length`).
    pub csv: csv::Limits,
    /// Uploads parsed at once (`--max-parallel-uploads`).
    pub max_parallel: usize,
    /// How long an upload waits for a parse slot before 503 (`--upload-queue-wait`).
    pub queue_wait: Duration,
    parses: Arc<Semaphore>,
}

impl UploadLimits {
    pub fn new(
        max_bytes: usize,
        csv: csv::Limits,
        max_parallel: usize,
        queue_wait: Duration,
    ) -> Self {
        UploadLimits {
            max_bytes,
            csv,
            max_parallel,
            queue_wait,
            parses: Arc::new(Semaphore::new(max_parallel.max(1))),
        }
    }

    /// A parse slot: waits up to `queue_wait` for one (the body is not read meanwhile, so a
    /// waiting upload costs no memory), then 503 with `Retry-After`.
    pub async fn slot(&self) -> Result<OwnedSemaphorePermit, Error> {
        match tokio::time::timeout(self.queue_wait, self.parses.clone().acquire_owned()).await {
            Ok(Ok(permit)) => Ok(permit),
            _ => Err(Error::busy(
                format!(
                    "{} uploads are being parsed, the limit (max_parallel_uploads), and none finished within {} s (upload_queue_wait); retry shortly",
                    self.max_parallel,
                    self.queue_wait.as_secs_f64()
                ),
                serde_json::json!({"limit": "max_parallel_uploads", "value": self.max_parallel}),
            )),
        }
    }
}

/// Why the parse thread stopped early.
enum Stop {
    Refused(CsvError),
    /// The reading side went away (the client disconnected or the body failed).
    Abandoned,
}

/// Raises the flag when dropped: the parse thread stops at its next chunk once the request
/// that fed it is gone.
struct RaiseOnDrop(Arc<AtomicBool>);

impl Drop for RaiseOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// Parses `chunks` as a dataset of `kind` while they arrive; returns the table and the
/// SHA-256 of the bytes. Refuses past `limits.max_bytes` with 413 as soon as the count passes it.
pub async fn parse(
    kind: DatasetKind,
    limits: &UploadLimits,
    mut chunks: Chunks<'_>,
) -> Result<(Table, String), Error> {
    let (tx, rx) = mpsc::channel::<Option<Bytes>>(4);
    let abandoned = Arc::new(AtomicBool::new(false));
    let _raise = RaiseOnDrop(abandoned.clone());
    let csv_limits = limits.csv;
    let task = tokio::task::spawn_blocking(move || parse_chunks(rx, kind, csv_limits, &abandoned));
    let mut total = 0usize;
    let read = async {
        while let Some(chunk) = chunks.next().await {
            let chunk = chunk?;
            total += chunk.len();
            if total > limits.max_bytes {
                return Err(Error::too_large(limits.max_bytes));
            }
            if tx.send(Some(chunk)).await.is_err() {
                return Ok(()); // the parser refused the data; its error is the answer
            }
        }
        let _ = tx.send(None).await;
        Ok(())
    };
    let read = read.await;
    drop(tx);
    let parsed = task.await.map_err(Error::internal)?;
    read?;
    match parsed {
        Ok(done) => Ok(done),
        Err(Stop::Refused(e)) => Err(Error::Csv(e)),
        Err(Stop::Abandoned) => Err(Error::malformed("the upload ended early")),
    }
}

fn parse_chunks(
    mut rx: mpsc::Receiver<Option<Bytes>>,
    kind: DatasetKind,
    limits: csv::Limits,
    abandoned: &AtomicBool,
) -> Result<(Table, String), Stop> {
    let mut parser = Parser::new(kind, limits);
    let mut sha = Sha256::new();
    loop {
        match rx.blocking_recv() {
            Some(Some(chunk)) => {
                if abandoned.load(Ordering::Relaxed) {
                    return Err(Stop::Abandoned);
                }
                sha.update(&chunk);
                parser.feed(&chunk).map_err(Stop::Refused)?;
            }
            Some(None) => break,
            None => return Err(Stop::Abandoned),
        }
    }
    let table = parser.finish().map_err(Stop::Refused)?;
    Ok((table, hex::encode(sha.finalize())))
}
