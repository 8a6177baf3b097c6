//! Accepting connections: HTTP/1.1 over hyper with the deadlines that keep a
//! slow client from holding the server, the peer address for the rate limit
//! and the logs, and a graceful shutdown.
//!
//! - A request's headers must arrive within [`Timeouts::headers`]. hyper
//!   starts that clock whenever it waits for a request head, so the same
//!   deadline ends a kept-alive connection that sends nothing more.
//! - A request's body must keep up a minimum average rate once a grace
//!   period is over ([`BodyDeadline`]): one byte a second holds nothing. Only
//!   the time the server spends waiting on the client counts: while a handler
//!   is not reading (an upload waiting for its slot), the client is not late.
//!
//! `axum::serve` has none of these deadlines; this loop is what it does,
//! plus them.

use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;

use axum::Router;
use axum::body::{Body, Bytes, HttpBody};
use axum::extract::ConnectInfo;
use http_body::{Frame, SizeHint};
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::net::TcpListener;
use tokio::time::{Instant, Sleep};
use tower::ServiceExt as _;

/// How long a client may take.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeouts {
    /// For a request's headers, and for the next request on a kept-alive connection.
    pub headers: Duration,
    /// A body may be slower than [`Self::body_min_rate`] for this long.
    pub body_grace: Duration,
    /// The least average rate of a body after the grace, in bytes per second.
    pub body_min_rate: u64,
    /// The longest any body may take, however fast.
    pub body_max: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            headers: Duration::from_secs(10),
            body_grace: Duration::from_secs(20),
            // 8 KiB/s: a 256 MiB upload may take 9 hours; one byte a second is cut off after the grace.
            body_min_rate: 8 << 10,
            body_max: Duration::from_secs(4 * 3600),
        }
    }
}

/// How long open connections may finish their requests after a shutdown signal.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(10);

/// Serves `app` on `listener` until `shutdown` completes, then lets open
/// requests finish (for at most [`SHUTDOWN_GRACE`]).
pub async fn serve(
    listener: TcpListener,
    app: Router,
    timeouts: Timeouts,
    shutdown: impl Future<Output = ()>,
) -> std::io::Result<()> {
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder.timer(TokioTimer::new()).header_read_timeout(timeouts.headers).keep_alive(true);
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
                Err(e) => {
                    // Out of file descriptors, or a connection reset before it was
                    // taken: wait a little rather than spin.
                    tracing::warn!("accepting a connection: {e}");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let _ = stream.set_nodelay(true);
        let app = app.clone();
        let service = hyper::service::service_fn(move |mut request: hyper::Request<Incoming>| {
            request.extensions_mut().insert(ConnectInfo(peer));
            let request = request.map(|body| Body::new(BodyDeadline::new(body, timeouts)));
            app.clone().oneshot(request)
        });
        let connection = graceful.watch(builder.serve_connection(TokioIo::new(stream), service));
        tokio::spawn(async move {
            if let Err(e) = connection.await {
                tracing::debug!(%peer, "connection ended: {e}");
            }
        });
    }
    drop(listener);
    if tokio::time::timeout(SHUTDOWN_GRACE, graceful.shutdown()).await.is_err() {
        tracing::info!("connections still open {} s after the shutdown signal: closed", SHUTDOWN_GRACE.as_secs());
    }
    Ok(())
}

/// The error of a body that came too slowly: it names the rule it broke.
#[derive(Debug, thiserror::Error)]
#[error(
    "the request body came too slowly (less than {} KiB/s on average after {} s, or longer than {} s in all)",
    .0.body_min_rate >> 10, .0.body_grace.as_secs(), .0.body_max.as_secs()
)]
pub struct BodyTooSlow(Timeouts);

impl BodyTooSlow {
    /// Whether `error` or one of its sources is a body that came too slowly.
    pub fn caused(error: &(dyn std::error::Error + 'static)) -> bool {
        let mut e = Some(error);
        while let Some(err) = e {
            if err.is::<BodyTooSlow>() {
                return true;
            }
            e = err.source();
        }
        false
    }
}

/// A request body with a deadline: after [`Timeouts::body_grace`] of waiting
/// it must have come at [`Timeouts::body_min_rate`] on average, and it may
/// never take longer than [`Timeouts::body_max`] of waiting.
#[derive(Debug)]
pub struct BodyDeadline {
    inner: Incoming,
    timeouts: Timeouts,
    received: u64,
    /// Time spent waiting on the client before the current wait.
    waited: Duration,
    /// When the current wait began (`None`: nobody is polling).
    waiting_since: Option<Instant>,
    sleep: Pin<Box<Sleep>>,
}

impl BodyDeadline {
    fn new(inner: Incoming, timeouts: Timeouts) -> Self {
        BodyDeadline {
            inner,
            timeouts,
            received: 0,
            waited: Duration::ZERO,
            waiting_since: None,
            sleep: Box::pin(tokio::time::sleep(Duration::ZERO)),
        }
    }

    /// The waiting this body may have done in all, given what it sent.
    fn allowance(&self) -> Duration {
        let t = self.timeouts;
        let by_rate = t.body_grace + Duration::from_secs_f64(self.received as f64 / t.body_min_rate.max(1) as f64);
        by_rate.min(t.body_max)
    }
}

impl HttpBody for BodyDeadline {
    type Data = Bytes;
    type Error = Box<dyn std::error::Error + Send + Sync>;

    fn poll_frame(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Result<Frame<Bytes>, Self::Error>>> {
        let this = self.get_mut();
        let now = Instant::now();
        let since = match this.waiting_since {
            Some(since) => since,
            None => {
                this.waiting_since = Some(now);
                let left = this.allowance().saturating_sub(this.waited);
                this.sleep.as_mut().reset(now + left);
                now
            }
        };
        match Pin::new(&mut this.inner).poll_frame(cx) {
            Poll::Ready(frame) => {
                this.waited += now.saturating_duration_since(since);
                this.waiting_since = None;
                if let Some(Ok(f)) = &frame
                    && let Some(data) = f.data_ref()
                {
                    this.received += data.len() as u64;
                }
                Poll::Ready(frame.map(|r| r.map_err(Into::into)))
            }
            Poll::Pending => match this.sleep.as_mut().poll(cx) {
                Poll::Ready(()) => Poll::Ready(Some(Err(Box::new(BodyTooSlow(this.timeouts))))),
                Poll::Pending => Poll::Pending,
            },
        }
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}
