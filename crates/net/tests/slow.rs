//! The limits on real sockets on loopback: clients that never finish their headers are cut
//! off after the timeout while a good client is served, and the connection cap closes one
//! connection too many at once.

use std::time::{Duration, Instant};
use storey_net::{Limits, serve};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

async fn start(
    limits: Limits,
) -> (std::net::SocketAddr, tokio::sync::oneshot::Sender<()>, tokio::task::JoinHandle<()>) {
    let app = axum::Router::new().route("/", axum::routing::get(|| async { "ok" }));
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(serve(listener, app, limits, async {
        let _ = rx.await;
    }));
    (addr, tx, task)
}

async fn get(addr: std::net::SocketAddr) -> String {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET / HTTP/1.1\r\nhost: x\r\nconnection: close\r\n\r\n").await.unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).await.unwrap();
    out
}

/// Reads until the server closes (Ok(0) or a reset); returns when, or None past `within`.
async fn closed_within(s: &mut TcpStream, within: Duration) -> Option<Instant> {
    let mut buf = [0u8; 256];
    let end = tokio::time::Instant::now() + within;
    loop {
        match tokio::time::timeout_at(end, s.read(&mut buf)).await {
            Err(_) => return None,
            Ok(Ok(0)) | Ok(Err(_)) => return Some(Instant::now()),
            Ok(Ok(_)) => {}
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn half_open_requests_are_cut_off_after_the_header_timeout_and_a_good_client_is_served() {
    let timeout = Duration::from_millis(400);
    let (addr, stop, task) = start(Limits { header_timeout: timeout, max_connections: 512 }).await;
    let started = Instant::now();
    let mut slow = Vec::new();
    for i in 0..200 {
        let mut s = TcpStream::connect(addr).await.unwrap();
        // Half of them send part of a head, half nothing at all.
        if i % 2 == 0 {
            s.write_all(b"GET / HTTP/1.1\r\nhost: x\r\nx-slow: ").await.unwrap();
        }
        slow.push(s);
    }
    // The good client while all 200 are held.
    let reply = get(addr).await;
    assert!(reply.starts_with("HTTP/1.1 200") && reply.ends_with("ok"), "{reply}");
    // Every slow one is closed, none before the timeout, all within it plus a margin.
    for (i, s) in slow.iter_mut().enumerate() {
        let at = closed_within(s, Duration::from_secs(5)).await;
        let at = at.unwrap_or_else(|| panic!("slow socket {i} still open after 5 s"));
        assert!(at - started >= timeout - Duration::from_millis(50), "socket {i} closed before the timeout");
    }
    assert!(started.elapsed() < timeout + Duration::from_secs(3), "{:?}", started.elapsed());
    // A slow client trickling a byte at a time is cut off too.
    let mut trickle = TcpStream::connect(addr).await.unwrap();
    let t0 = Instant::now();
    let mut cut = false;
    for b in b"GET / HTTP/1.1\r\nhost: xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx".iter() {
        if trickle.write_all(&[*b]).await.is_err() {
            cut = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        if t0.elapsed() > Duration::from_secs(3) {
            break;
        }
    }
    let closed = cut || closed_within(&mut trickle, Duration::from_secs(2)).await.is_some();
    assert!(closed && t0.elapsed() < Duration::from_secs(3), "a trickling client was held {:?}", t0.elapsed());
    let _ = stop.send(());
    tokio::time::timeout(Duration::from_secs(5), task).await.expect("shutdown").unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_connection_past_the_cap_is_closed_at_once_and_served_when_one_goes() {
    let (addr, stop, task) = start(Limits { header_timeout: Duration::from_secs(30), max_connections: 4 }).await;
    let mut held = Vec::new();
    for _ in 0..4 {
        held.push(TcpStream::connect(addr).await.unwrap());
    }
    // Let the server accept the four.
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut extra = TcpStream::connect(addr).await.unwrap();
    let t0 = Instant::now();
    assert!(closed_within(&mut extra, Duration::from_secs(2)).await.is_some(), "the fifth connection was kept");
    assert!(t0.elapsed() < Duration::from_secs(1));
    drop(held.pop());
    tokio::time::sleep(Duration::from_millis(100)).await;
    let reply = get(addr).await;
    assert!(reply.starts_with("HTTP/1.1 200"), "{reply}");
    let _ = stop.send(());
    drop(held);
    tokio::time::timeout(Duration::from_secs(5), task).await.expect("shutdown").unwrap();
}
