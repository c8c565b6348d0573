//! The accept loop: HTTP/1.1 and h2c on one port, with the limits a service on a shared
//! network needs. A connection that does not finish its request headers within the header
//! timeout, or shows no traffic for the idle timeout, is closed; a request body must arrive
//! within the body timeout plus the time a 64 KiB/s link needs for it; connections beyond
//! the cap are answered 503 and closed. Open SSE and WatchJob streams stay alive: SSE
//! sends comments and HTTP/2 sends pings every [`NetConfig::keep_alive`].

use std::convert::Infallible;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use axum::body::{Body, Bytes};
use http_body::{Body as HttpBody, Frame, SizeHint};
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto::Builder;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Semaphore, watch};
use tokio_util::sync::CancellationToken;
use tower::ServiceExt;

use crate::error::Error;
use crate::http::error::ApiError;

/// The rate a request body is allowed to take on top of the body timeout.
pub const BODY_MIN_RATE: u64 = 64 * 1024;

/// Connection limits (`calib serve --header-timeout --body-timeout --idle-timeout
/// --max-connections`).
#[derive(Debug, Clone, Copy)]
pub struct NetConfig {
    pub header_timeout: Duration,
    pub body_timeout: Duration,
    pub idle_timeout: Duration,
    pub max_connections: usize,
}

impl NetConfig {
    /// How often SSE comments and HTTP/2 pings go out on open connections: well inside
    /// the idle timeout, at most every 15 s.
    pub fn keep_alive(&self) -> Duration {
        (self.idle_timeout / 3).clamp(Duration::from_millis(200), Duration::from_secs(15))
    }
}

/// A request body that did not arrive in time.
#[derive(Debug, Clone, Copy)]
pub struct BodyTimedOut {
    pub timeout: Duration,
    pub received: u64,
}

impl std::fmt::Display for BodyTimedOut {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the request body was too slow: {} bytes arrived, the limit is the body timeout of {} s (body_timeout) plus 1 s per {} KiB",
            self.received,
            self.timeout.as_secs_f64(),
            BODY_MIN_RATE / 1024
        )
    }
}

impl std::error::Error for BodyTimedOut {}

impl BodyTimedOut {
    /// The timeout anywhere in an error's chain of sources.
    pub fn find<'a>(mut e: &'a (dyn std::error::Error + 'static)) -> Option<&'a BodyTimedOut> {
        loop {
            if let Some(t) = e.downcast_ref::<BodyTimedOut>() {
                return Some(t);
            }
            e = e.source()?;
        }
    }

    pub fn error(&self) -> Error {
        Error::TimedOut {
            message: self.to_string(),
            details: serde_json::json!({
                "limit": "body_timeout",
                "value": self.timeout.as_secs_f64(),
                "received": self.received,
            }),
        }
    }

    pub fn api_error(&self) -> ApiError {
        self.error().into()
    }
}

/// A request body with a deadline: `timeout` from its first poll, extended by 1 s per
/// [`BODY_MIN_RATE`] bytes received.
pub struct TimeoutBody<B> {
    inner: B,
    timeout: Duration,
    started: Option<Instant>,
    received: u64,
    sleep: Option<Pin<Box<tokio::time::Sleep>>>,
}

impl<B> TimeoutBody<B> {
    pub fn new(inner: B, timeout: Duration) -> Self {
        TimeoutBody {
            inner,
            timeout,
            started: None,
            received: 0,
            sleep: None,
        }
    }

    fn deadline(&self, started: Instant) -> tokio::time::Instant {
        let allowance = Duration::from_secs_f64(self.received as f64 / BODY_MIN_RATE as f64);
        (started + self.timeout + allowance).into()
    }
}

impl<B> HttpBody for TimeoutBody<B>
where
    B: HttpBody<Data = Bytes> + Unpin,
    B::Error: Into<Box<dyn std::error::Error + Send + Sync>>,
{
    type Data = Bytes;
    type Error = Box<dyn std::error::Error + Send + Sync>;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, Self::Error>>> {
        let this = &mut *self;
        let started = *this.started.get_or_insert_with(Instant::now);
        match Pin::new(&mut this.inner).poll_frame(cx) {
            Poll::Ready(Some(Ok(frame))) => {
                if let Some(d) = frame.data_ref() {
                    this.received += d.len() as u64;
                    let deadline = this.deadline(started);
                    if let Some(s) = this.sleep.as_mut() {
                        s.as_mut().reset(deadline);
                    }
                }
                Poll::Ready(Some(Ok(frame)))
            }
            Poll::Ready(Some(Err(e))) => Poll::Ready(Some(Err(e.into()))),
            Poll::Ready(None) => Poll::Ready(None),
            Poll::Pending => {
                let deadline = this.deadline(started);
                let sleep = this
                    .sleep
                    .get_or_insert_with(|| Box::pin(tokio::time::sleep_until(deadline)));
                match sleep.as_mut().poll(cx) {
                    Poll::Ready(()) => Poll::Ready(Some(Err(Box::new(BodyTimedOut {
                        timeout: this.timeout,
                        received: this.received,
                    })))),
                    Poll::Pending => Poll::Pending,
                }
            }
        }
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

/// When a connection last read or wrote, and whether it has read anything yet.
struct Activity {
    origin: Instant,
    last_ms: AtomicU64,
    read_any: AtomicBool,
}

impl Activity {
    fn touch(&self, read: bool) {
        self.last_ms
            .store(self.origin.elapsed().as_millis() as u64, Ordering::Relaxed);
        if read {
            self.read_any.store(true, Ordering::Relaxed);
        }
    }

    /// Resolves once the connection was quiet for `idle` (`first` until it sent a byte).
    async fn quiet_for(&self, first: Duration, idle: Duration) {
        loop {
            let limit = if self.read_any.load(Ordering::Relaxed) {
                idle
            } else {
                first
            };
            let last = self.origin + Duration::from_millis(self.last_ms.load(Ordering::Relaxed));
            let deadline = last + limit;
            if Instant::now() >= deadline {
                return;
            }
            tokio::time::sleep_until(deadline.into()).await;
        }
    }
}

/// A TCP stream that records its traffic in an [`Activity`].
struct Tracked {
    stream: TcpStream,
    activity: Arc<Activity>,
}

impl AsyncRead for Tracked {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let before = buf.filled().len();
        let r = Pin::new(&mut self.stream).poll_read(cx, buf);
        if matches!(r, Poll::Ready(Ok(()))) && buf.filled().len() > before {
            self.activity.touch(true);
        }
        r
    }
}

impl AsyncWrite for Tracked {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        let r = Pin::new(&mut self.stream).poll_write(cx, buf);
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            self.activity.touch(false);
        }
        r
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.stream).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.stream).poll_shutdown(cx)
    }
}

/// The answer to a connection beyond the cap, written without waiting.
fn over_capacity_response(cap: usize) -> Vec<u8> {
    let body = serde_json::json!({"error": {"code": "busy", "message": format!(
        "the server has {cap} open connections, the limit (max_connections); retry shortly"),
        "details": {"limit": "max_connections", "value": cap}}})
    .to_string();
    format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/json\r\nretry-after: 1\r\nconnection: close\r\ncontent-length: {}\r\n\r\n{body}",
        body.len()
    )
    .into_bytes()
}

/// Serves `app` on `listener` until `shutdown`, then lets open connections finish (open
/// streams end at shutdown on their own).
pub async fn serve(
    listener: TcpListener,
    app: axum::Router,
    cfg: NetConfig,
    shutdown: CancellationToken,
) {
    let slots = Arc::new(Semaphore::new(cfg.max_connections.max(1)));
    // Every connection task holds a receiver; `closed()` resolves when the last one ends.
    let (close_tx, close_rx) = watch::channel(());
    let mut last_warning: Option<Instant> = None;
    let mut warn = |what: String| {
        if last_warning.is_none_or(|t| t.elapsed() > Duration::from_secs(5)) {
            tracing::warn!("{what}");
            last_warning = Some(Instant::now());
        }
    };
    loop {
        let (stream, peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(c) => c,
                Err(e) => {
                    // Out of descriptors and the like: back off instead of spinning.
                    warn(format!("accepting a connection failed: {e}"));
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            _ = shutdown.cancelled() => break,
        };
        let Ok(slot) = slots.clone().try_acquire_owned() else {
            warn(format!(
                "refusing connections beyond max_connections = {}",
                cfg.max_connections
            ));
            let _ = stream.try_write(&over_capacity_response(cfg.max_connections));
            continue;
        };
        let _ = stream.set_nodelay(true);
        let activity = Arc::new(Activity {
            origin: Instant::now(),
            last_ms: AtomicU64::new(0),
            read_any: AtomicBool::new(false),
        });
        let io = TokioIo::new(Tracked {
            stream,
            activity: activity.clone(),
        });
        let app = app.clone();
        let body_timeout = cfg.body_timeout;
        let service =
            hyper::service::service_fn(move |req: hyper::Request<hyper::body::Incoming>| {
                let req = req.map(|b| Body::new(TimeoutBody::new(b, body_timeout)));
                let app = app.clone();
                async move { app.oneshot(req).await.map_err(|e: Infallible| match e {}) }
            });
        let shutdown = shutdown.clone();
        let close_rx = close_rx.clone();
        tokio::spawn(async move {
            let mut builder = Builder::new(TokioExecutor::new());
            builder
                .http1()
                .timer(TokioTimer::new())
                .header_read_timeout(cfg.header_timeout);
            builder
                .http2()
                .timer(TokioTimer::new())
                .keep_alive_interval(cfg.keep_alive())
                .keep_alive_timeout(cfg.keep_alive().max(Duration::from_secs(5)));
            let conn = builder.serve_connection_with_upgrades(io, service);
            let mut conn = std::pin::pin!(conn);
            let mut draining = false;
            loop {
                tokio::select! {
                    r = conn.as_mut() => {
                        if let Err(e) = r {
                            tracing::debug!(%peer, error = %e, "connection ended with an error");
                        }
                        break;
                    }
                    _ = activity.quiet_for(cfg.header_timeout, cfg.idle_timeout) => {
                        tracing::debug!(%peer, "closing an idle connection");
                        break;
                    }
                    _ = shutdown.cancelled(), if !draining => {
                        draining = true;
                        conn.as_mut().graceful_shutdown();
                    }
                }
            }
            drop(slot);
            drop(close_rx);
        });
    }
    drop(listener);
    drop(close_rx);
    close_tx.closed().await;
}
