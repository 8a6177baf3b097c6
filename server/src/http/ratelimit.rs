//! Requests per client: a token bucket per client address, refilled at the
//! configured rate, holding up to two seconds' worth (a page and its
//! stylesheet, or a burst of polls, pass). Over the limit the answer is 429
//! with Retry-After. The client is the connection's peer address, or behind
//! a trusted reverse proxy the address it forwards (`client::ClientAddr`).

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::extract::{Request, State};
use axum::http::StatusCode;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::{AppState, HttpError};

/// The default requests per second per client of `mapbench serve`.
pub const DEFAULT_RATE_LIMIT: u32 = 20;

/// Clients remembered before idle ones are forgotten (a full bucket is the
/// same as none), so that many addresses cannot grow the map without bound.
const MAX_CLIENTS: usize = 10_000;

#[derive(Debug)]
pub struct RateLimiter {
    /// Tokens per second.
    rate: f64,
    burst: f64,
    clients: Mutex<HashMap<IpAddr, Bucket>>,
}

#[derive(Debug, Clone, Copy)]
struct Bucket {
    tokens: f64,
    at: Instant,
}

impl RateLimiter {
    /// `None` when `per_second` is 0 (no limit).
    pub fn new(per_second: u32) -> Option<Self> {
        (per_second > 0).then(|| RateLimiter {
            rate: f64::from(per_second),
            burst: 2.0 * f64::from(per_second),
            clients: Mutex::new(HashMap::new()),
        })
    }

    /// Takes a token for `client` at `now`, or says how long until one is there.
    fn take(&self, client: IpAddr, now: Instant) -> Result<(), Duration> {
        let mut clients = self.clients.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if clients.len() >= MAX_CLIENTS {
            let full_after = Duration::from_secs_f64(self.burst / self.rate);
            clients.retain(|_, b| now.duration_since(b.at) < full_after);
        }
        let b = clients.entry(client).or_insert(Bucket { tokens: self.burst, at: now });
        b.tokens = (b.tokens + now.duration_since(b.at).as_secs_f64() * self.rate).min(self.burst);
        b.at = now;
        if b.tokens >= 1.0 {
            b.tokens -= 1.0;
            Ok(())
        } else {
            Err(Duration::from_secs_f64((1.0 - b.tokens) / self.rate))
        }
    }
}

/// Middleware: refuses a client over its rate with 429 and Retry-After.
/// Requests without a peer address (none in `serve`), the health and
/// readiness checks and the Prometheus scrapes pass.
pub async fn limit(State(state): State<Arc<AppState>>, request: Request, next: Next) -> Response {
    let (Some(limiter), Some(super::client::ClientAddr(client))) =
        (state.rate_limiter.as_ref(), request.extensions().get::<super::client::ClientAddr>().copied())
    else {
        return next.run(request).await;
    };
    // An orchestrator's probes and Prometheus's scrapes come from one address, often.
    let path = request.uri().path();
    if path.ends_with("/healthz") || path == "/readyz" || path == "/metrics" {
        return next.run(request).await;
    }
    match limiter.take(client, Instant::now()) {
        Ok(()) => next.run(request).await,
        Err(wait) => {
            let seconds = wait.as_secs_f64().ceil().max(1.0) as u64;
            let mut e = HttpError::new(
                StatusCode::TOO_MANY_REQUESTS,
                format!(
                    "too many requests from {}: at most {} per second; try again in {seconds} s",
                    client, limiter.rate
                ),
            );
            e.retry_after = Some(seconds);
            e.into_response()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bucket_allows_its_burst_then_the_rate() {
        let l = RateLimiter::new(5).unwrap();
        let ip: IpAddr = "127.0.0.1".parse().unwrap();
        let t0 = Instant::now();
        for _ in 0..10 {
            assert!(l.take(ip, t0).is_ok(), "a burst of two seconds' worth");
        }
        let wait = l.take(ip, t0).unwrap_err();
        assert!((0.19..=0.21).contains(&wait.as_secs_f64()), "one token every 0.2 s: {wait:?}");
        assert!(l.take(ip, t0 + Duration::from_millis(200)).is_ok());
        assert!(l.take(ip, t0 + Duration::from_millis(200)).is_err());
        let other: IpAddr = "127.0.0.2".parse().unwrap();
        assert!(l.take(other, t0).is_ok(), "each client has its own bucket");
        assert!(RateLimiter::new(0).is_none(), "0 turns it off");
    }

    #[test]
    fn idle_clients_are_forgotten_when_there_are_many() {
        let l = RateLimiter::new(1000).unwrap();
        let t0 = Instant::now();
        for k in 0..MAX_CLIENTS as u32 {
            l.take(IpAddr::from(k.to_be_bytes()), t0).unwrap();
        }
        let later = t0 + Duration::from_secs(3);
        l.take("10.0.0.1".parse().unwrap(), later).unwrap();
        assert_eq!(l.clients.lock().unwrap().len(), 1, "only the new client is left");
    }
}
