//! storey-net: how storey's servers (the elevator API, the control center) serve their axum
//! routers, with the limits a server on a building's network owes its good clients when
//! other clients are slow or hostile:
//!
//! - a **header-read timeout**: a connection must deliver a whole request head within
//!   [`Limits::header_timeout`] of being accepted, and again of each keep-alive request
//!   (hyper's HTTP/1 `header_read_timeout`, which also runs while a kept-alive connection
//!   waits for its next request). A client that opens sockets and sends nothing, or sends
//!   its headers a byte at a time, is cut off; axum's own `serve` sets no timer, so it held
//!   such sockets for good;
//! - a **connection cap**: at most [`Limits::max_connections`] HTTP connections at once;
//!   one more is closed as it is accepted, before it costs more than its descriptor. An
//!   upgraded connection (a WebSocket) leaves the count: each server limits its sockets
//!   itself (per token, per robot);
//! - accept errors (out of descriptors) pause the loop for 50 ms instead of spinning;
//! - graceful shutdown: once `shutdown` resolves nothing more is accepted and every
//!   connection finishes the request it serves;
//! - [`security_headers`], a layer both servers put on every response:
//!   `X-Content-Type-Options: nosniff`, `Referrer-Policy: no-referrer` (a recipient's link
//!   carries its token in the path), `X-Frame-Options: DENY`, and `Cache-Control: no-store`
//!   unless the handler set its own caching.
//!
//! ```no_run
//! # async fn f() -> std::io::Result<()> {
//! let app = axum::Router::new().route("/", axum::routing::get(|| async { "ok" }));
//! let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
//! storey_net::serve(listener, app, storey_net::Limits::default(), std::future::pending()).await;
//! # Ok(()) }
//! ```

use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::sync::{Semaphore, watch};
use tokio::task::JoinSet;

/// The limits of [`serve`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Longest wait for a request's head (request line and headers), from the accept or
    /// from the end of the previous response. Default 10 s.
    pub header_timeout: Duration,
    /// HTTP connections served at once. Default 512.
    pub max_connections: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { header_timeout: Duration::from_secs(10), max_connections: 512 }
    }
}

impl Limits {
    /// Checks the numbers; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.header_timeout < Duration::from_millis(10) || self.header_timeout > Duration::from_secs(600) {
            return Err("header_timeout: must be in [0.01, 600] s".into());
        }
        if self.max_connections == 0 {
            return Err("max_connections: must be at least 1".into());
        }
        Ok(())
    }
}

/// Adds the headers of the module doc to every response of `router`.
pub fn security_headers<S: Clone + Send + Sync + 'static>(router: axum::Router<S>) -> axum::Router<S> {
    router.layer(axum::middleware::map_response(|mut r: axum::response::Response| async move {
        use axum::http::{HeaderValue, header};
        let h = r.headers_mut();
        h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
        h.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
        h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
        h.entry(header::CACHE_CONTROL).or_insert(HeaderValue::from_static("no-store"));
        r
    }))
}

/// Serves `app` on `listener` under `limits` until `shutdown` resolves, then lets every
/// connection finish the request it serves and returns.
pub async fn serve(listener: TcpListener, app: axum::Router, limits: Limits, shutdown: impl Future<Output = ()>) {
    let permits = Arc::new(Semaphore::new(limits.max_connections.max(1)));
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut conns = JoinSet::new();
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let accepted = tokio::select! {
            _ = &mut shutdown => break,
            a = listener.accept() => a,
            // Reap finished connections as they end, so the set stays small.
            Some(_) = conns.join_next(), if !conns.is_empty() => continue,
        };
        let (stream, _peer) = match accepted {
            Ok(x) => x,
            Err(_) => {
                // EMFILE and the like: give the descriptors a moment to come back.
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let Ok(permit) = permits.clone().try_acquire_owned() else {
            drop(stream);
            continue;
        };
        let service = TowerToHyperService::new(app.clone());
        let mut stop = stop_rx.clone();
        conns.spawn(async move {
            let _permit = permit;
            let mut builder = http1::Builder::new();
            builder.timer(TokioTimer::new()).header_read_timeout(limits.header_timeout);
            let conn = builder.serve_connection(TokioIo::new(stream), service).with_upgrades();
            let mut conn = std::pin::pin!(conn);
            tokio::select! {
                _ = conn.as_mut() => return,
                _ = stop.wait_for(|s| *s) => conn.as_mut().graceful_shutdown(),
            }
            let _ = conn.await;
        });
    }
    let _ = stop_tx.send(true);
    while conns.join_next().await.is_some() {}
}

/// What a test of a server behind [`serve`] needs to play the slow client: sockets that
/// send part of a request head and stop, and the check that the server let them go.
pub mod probe {
    use std::net::SocketAddr;
    use std::time::Duration;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio::net::TcpStream;

    /// Opens `n` connections to `addr`, each sending `head` (an unfinished request head).
    pub async fn half_open(addr: SocketAddr, n: usize, head: &[u8]) -> std::io::Result<Vec<TcpStream>> {
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let mut s = TcpStream::connect(addr).await?;
            s.write_all(head).await?;
            out.push(s);
        }
        Ok(out)
    }

    /// Waits until the server has closed every socket (end of stream or a reset), at most
    /// `within` each; the index of the first one still open, if any.
    pub async fn first_still_open(sockets: &mut [TcpStream], within: Duration) -> Option<usize> {
        for (i, s) in sockets.iter_mut().enumerate() {
            let mut b = [0u8; 256];
            loop {
                match tokio::time::timeout(within, s.read(&mut b)).await {
                    Err(_) => return Some(i),
                    Ok(Ok(0)) | Ok(Err(_)) => break,
                    Ok(Ok(_)) => {}
                }
            }
        }
        None
    }
}
