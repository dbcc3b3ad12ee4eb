//! Helpers the socket tests share: the quiet building B served on an ephemeral loopback
//! port, raw WebSockets with tokens from the server's own endpoint, the token exchange by
//! hand.
#![allow(dead_code)]

use futures_util::StreamExt;
use std::time::Duration;
use storey_elevator::SiteOptions;
use storey_elevator::client::{ClientOptions, Link};
use storey_elevator::server::{Server, ServerOptions};
use storey_sim::{BuildingSpec, Sim};
use tokio_tungstenite::tungstenite::{self, Message, client::IntoClientRequest};

/// A raw client socket.
pub type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Bank seconds per real second in these tests.
pub const SPEED: f64 = 10.0;

pub fn quiet_b() -> Sim {
    let mut spec = BuildingSpec::builtin("B").expect("built-in");
    spec.people.per_floor = 0;
    Sim::new(spec)
}

/// The tests' server options: `SPEED`, a 20 ms tick, client `robot` with secret `s3cret`.
pub fn options(site: SiteOptions) -> ServerOptions {
    ServerOptions {
        site,
        speed: SPEED,
        tick_s: 0.02,
        client_id: "robot".into(),
        client_secret: "s3cret".into(),
        ..ServerOptions::default()
    }
}

pub fn serve(rt: &tokio::runtime::Runtime, site: SiteOptions) -> Server<Sim> {
    let options = options(site);
    rt.block_on(Server::start(quiet_b(), options, "127.0.0.1:0".parse().unwrap())).expect("server starts")
}

pub fn link(server: &Server<Sim>) -> Link {
    let (id, secret) = server.credentials();
    let mut o = ClientOptions::new(&server.url(), &id, &secret);
    o.request_timeout_s = 2.0;
    Link::connect(o).expect("link")
}

pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap()
}

/// A raw socket with a token from the server's own endpoint.
pub async fn raw(
    server_url: &str,
    scope: &str,
) -> Result<tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>, u16> {
    let token = token(server_url, scope).await;
    raw_with(server_url, &token).await
}

pub async fn raw_with(
    server_url: &str,
    token: &str,
) -> Result<tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>, u16> {
    let url = format!("ws{}/stream-v2?accessToken={token}", server_url.strip_prefix("http").unwrap());
    let mut req = url.into_client_request().unwrap();
    req.headers_mut().insert("Sec-WebSocket-Protocol", "koneapi".parse().unwrap());
    match tokio_tungstenite::connect_async(req).await {
        Ok((ws, resp)) => {
            assert_eq!(resp.headers().get("sec-websocket-protocol").unwrap(), "koneapi");
            Ok(ws)
        }
        Err(tungstenite::Error::Http(r)) => Err(r.status().as_u16()),
        Err(e) => panic!("{e}"),
    }
}

/// The token exchange by hand, as KONE's examples do it (Basic auth, form body).
pub async fn token(server_url: &str, scope: &str) -> String {
    let url = server_url.to_string();
    let scope = scope.to_string();
    tokio::task::spawn_blocking(move || {
        let (status, body) = post_token(&url, "robot:s3cret", &scope);
        assert_eq!(status, 200, "{body}");
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        v["access_token"].as_str().unwrap().to_string()
    })
    .await
    .unwrap()
}

pub fn post_token(url: &str, cred: &str, scope: &str) -> (u16, String) {
    let (id, secret) = cred.split_once(':').unwrap();
    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
    let body = format!(
        "grant_type=client_credentials&scope={}",
        scope.replace(' ', "+").replace('/', "%2F").replace(':', "%3A")
    );
    let mut r = agent
        .post(&format!("{url}/api/v2/oauth2/token"))
        .header("Authorization", &storey_elevator::client::basic_auth(id, secret))
        .header("Content-Type", "application/x-www-form-urlencoded")
        .send(body.as_str())
        .unwrap();
    (r.status().as_u16(), r.body_mut().read_to_string().unwrap())
}

pub async fn next_text(
    ws: &mut tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>,
) -> Option<Message> {
    tokio::time::timeout(Duration::from_secs(3), ws.next()).await.ok().flatten().and_then(Result::ok)
}
