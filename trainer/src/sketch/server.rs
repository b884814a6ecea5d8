//! The sketch page's web server (loopback by default): the page and its script, compiled in
//! (`index.html`, `sketch.js`), the series as JSON, and the label changes, each checked and
//! saved before the answer.
//!
//! Endpoints: `GET /` (page), `GET /sketch.js`, `GET /api/series` (the history as JSON
//! arrays), `GET /api/labels` (`{"values": [[index, reward], …]}`), `POST /api/labels`
//! (`{"start": i, "values": [reward or null, …]}`, `Content-Type: application/json`:
//! samples `i…` set, `null` erases), `GET /api/slider` (`{"enabled": …, "max": λ}`) and
//! `POST /api/lambda` (`{"lambda": λ}`: moves the slider of the running controller named
//! with `--controller-config`, answered with the controller's reply).
//!
//! Who may ask ([`Access`]): every request must name this server in its `Host` (so a page
//! of another site that rebinds its DNS name to 127.0.0.1 is refused), must not come from
//! another origin (`Origin`), and every `/api/*` request must carry the token printed at
//! start (`X-Paint-Token`; 256 bits from the OS). The page and its script, which hold no
//! patient data, are served without it. Each connection is served on its own thread with
//! a deadline, so a client that stalls holds only its own connection.

use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use serde_json::json;

use crate::sketch::http::{read_request, write_response, HttpError, Request};
use crate::sketch::series::Series;
use crate::sketch::store::LabelStore;

const PAGE: &str = include_str!("index.html");
const SCRIPT: &str = include_str!("sketch.js");
/// Largest request body accepted (a stroke over 100,000 samples is ≈ 1 MB of JSON).
const MAX_BODY: usize = 32 << 20;
/// The header that carries the token.
pub const TOKEN_HEADER: &str = "x-paint-token";
/// Connections served at once; more are answered 503 at once.
const MAX_CONNECTIONS: usize = 32;
/// The time a client has to send its whole request.
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(20);

/// Binds the sketch server's socket: a port in use is a clear error.
pub fn bind(addr: IpAddr, port: u16) -> anyhow::Result<TcpListener> {
    TcpListener::bind(SocketAddr::new(addr, port)).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AddrInUse {
            anyhow::anyhow!(
                "port {port} on {addr} is in use (another sketch server?); choose another with --port, or --port 0 for a free one"
            )
        } else {
            anyhow::anyhow!("cannot listen on {addr}:{port}: {e}")
        }
    })
}

/// Who may use the server: its token and the `Host` values that name it.
#[derive(Debug, Clone)]
pub struct Access {
    token: String,
    local: SocketAddr,
}

impl Access {
    /// A fresh token (256 bits from the operating system) for a server listening on `local`.
    pub fn new(local: SocketAddr) -> anyhow::Result<Self> {
        let mut bytes = [0u8; 32];
        getrandom::fill(&mut bytes).map_err(|e| anyhow::anyhow!("drawing the page's token from the OS: {e}"))?;
        Ok(Self::with_token(local, bytes.iter().map(|b| format!("{b:02x}")).collect()))
    }

    /// A server on `local` with a given token (tests).
    pub fn with_token(local: SocketAddr, token: String) -> Self {
        Access { token, local }
    }

    /// The token the page must send.
    pub fn token(&self) -> &str {
        &self.token
    }

    /// The address to open: the page with its token.
    pub fn url(&self) -> String {
        let host = match self.local.ip() {
            ip if ip.is_unspecified() => format!("127.0.0.1:{}", self.local.port()),
            _ => self.local.to_string(),
        };
        format!("http://{host}/?token={}", self.token)
    }

    /// Whether `host` (a `Host` header or an origin's authority) names this server: a
    /// loopback name with its port, or the address it is bound to. Bound to every address
    /// (0.0.0.0 or ::), any IP literal with its port: a rebinding attack needs a DNS name.
    fn names_us(&self, host: &str) -> bool {
        let (name, port) = match host.strip_prefix('[') {
            Some(v6) => match v6.split_once("]:") {
                Some((ip, port)) => (ip, port),
                None => return false,
            },
            None => match host.rsplit_once(':') {
                Some((name, port)) if !name.contains(':') => (name, port),
                _ => return false,
            },
        };
        if port.parse::<u16>() != Ok(self.local.port()) {
            return false;
        }
        match name.parse::<IpAddr>() {
            Ok(ip) => ip.is_loopback() || ip == self.local.ip() || self.local.ip().is_unspecified(),
            Err(_) => name.eq_ignore_ascii_case("localhost"),
        }
    }

    /// Refuses (403) a request not addressed to this server, sent from another origin, or
    /// (under `/api/`) without the token.
    pub fn check(&self, request: &Request) -> Result<(), HttpError> {
        let refuse = |m: String| Err(HttpError::new(403, m));
        match request.header("host")? {
            None => return refuse("no Host header".into()),
            Some(h) if !self.names_us(h) => {
                return refuse(format!(
                    "Host {h:?} is not this server; open the address trainer sketch printed ({})",
                    self.url_without_token()
                ))
            }
            Some(_) => {}
        }
        if let Some(origin) = request.header("origin")? {
            let ours = origin.strip_prefix("http://").is_some_and(|h| self.names_us(h));
            if !ours {
                return refuse(format!("requests from {origin:?} are not accepted; only the sketch page may ask"));
            }
        }
        if request.path.starts_with("/api/") {
            let sent = request.header(TOKEN_HEADER)?.unwrap_or("");
            if !constant_time_eq(sent.as_bytes(), self.token.as_bytes()) {
                let what = if sent.is_empty() { "no token" } else { "a wrong token" };
                return refuse(format!(
                    "{what}: open the address trainer sketch printed (it ends in ?token=…); a restarted server has a new token"
                ));
            }
        }
        Ok(())
    }

    fn url_without_token(&self) -> String {
        self.url().split('?').next().unwrap_or_default().to_owned()
    }
}

/// Equality whose time does not depend on where the bytes differ.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

#[derive(serde::Deserialize)]
struct Change {
    start: usize,
    values: Vec<Option<f32>>,
}

/// An answer: status, content type, body.
type Answer = (u16, &'static str, Vec<u8>);

fn json_answer(status: u16, value: serde_json::Value) -> Answer {
    (status, "application/json", value.to_string().into_bytes())
}

fn error_answer(e: &HttpError) -> Answer {
    json_answer(e.status, json!({ "error": e.message }))
}

/// The running controller the page's λ slider moves.
#[derive(Debug, Clone)]
pub struct SliderLink {
    /// Its run's name (`run.name` of the run config).
    pub run: String,
    /// The largest λ the page offers (the policy's safe range's end).
    pub max_lambda: f64,
}

#[derive(serde::Deserialize)]
struct LambdaChange {
    lambda: f64,
}

/// What the server shares between its connections.
struct Shared<'a> {
    access: &'a Access,
    series: &'a Series,
    series_json: String,
    labels: Mutex<&'a mut LabelStore>,
    open: AtomicUsize,
    timeout: Duration,
    slider: Option<SliderLink>,
}

impl Shared<'_> {
    fn answer(&self, request: &Request) -> Answer {
        if let Err(e) = self.access.check(request) {
            tracing::warn!("sketch: refused {} {}: {}", request.method, request.path, e.message);
            return error_answer(&e);
        }
        let labels = || self.labels.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        match (request.method.as_str(), request.path.as_str()) {
            ("GET", "/") | ("GET", "/index.html") => (200, "text/html; charset=utf-8", PAGE.as_bytes().to_vec()),
            ("GET", "/sketch.js") => (200, "text/javascript; charset=utf-8", SCRIPT.as_bytes().to_vec()),
            ("GET", "/api/series") => (200, "application/json", self.series_json.as_bytes().to_vec()),
            ("GET", "/api/labels") => {
                let store = labels();
                let values: Vec<(usize, f32)> =
                    store.values().iter().enumerate().filter_map(|(i, v)| v.map(|v| (i, v))).collect();
                json_answer(
                    200,
                    json!({ "values": values, "labelled": values.len(), "file": store.path().display().to_string() }),
                )
            }
            ("POST", "/api/labels") => self.change(request, &mut labels()),
            ("GET", "/api/slider") => json_answer(
                200,
                json!({ "enabled": self.slider.is_some(), "max": self.slider.as_ref().map_or(0.0, |l| l.max_lambda) }),
            ),
            ("POST", "/api/lambda") => self.move_slider(request),
            (_, "/" | "/index.html" | "/sketch.js" | "/api/series" | "/api/labels" | "/api/slider" | "/api/lambda") => {
                error_answer(&HttpError::new(405, format!("{} is not served for {}", request.method, request.path)))
            }
            _ => error_answer(&HttpError::new(404, format!("no page {}", request.path))),
        }
    }

    /// Sends the page's λ to the linked controller and answers with its reply.
    fn move_slider(&self, request: &Request) -> Answer {
        let Some(link) = &self.slider else {
            return error_answer(&HttpError::new(
                409,
                "no controller is linked: start trainer sketch with --controller-config RUN.toml",
            ));
        };
        let lambda = match serde_json::from_slice::<LambdaChange>(&request.body) {
            Ok(c) => c.lambda,
            Err(e) => {
                return error_answer(&HttpError::new(400, format!("not a λ change ({e}); send {{\"lambda\": λ}}")))
            }
        };
        let sequence =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64);
        match controller::service::send_lambda(&link.run, lambda, sequence, Duration::from_secs(5)) {
            Ok(reply) if reply.taken == 1 => {
                tracing::info!("sketch: λ = {lambda} taken by run '{}' from tick {}", link.run, reply.from_tick);
                json_answer(200, json!({ "taken": true, "lambda": reply.lambda, "from_tick": reply.from_tick }))
            }
            Ok(reply) => {
                let message = format!(
                    "λ = {lambda} refused by the controller (its log says why); it serves λ = {}",
                    reply.lambda
                );
                tracing::warn!("sketch: {message}");
                error_answer(&HttpError::new(409, message))
            }
            Err(e) => {
                tracing::warn!("sketch: λ = {lambda}: {e:#}");
                error_answer(&HttpError::new(504, format!("{e:#}")))
            }
        }
    }

    fn change(&self, request: &Request, store: &mut LabelStore) -> Answer {
        let media = request.header("content-type").ok().flatten().unwrap_or("");
        let media = media.split(';').next().unwrap_or("").trim();
        if !media.eq_ignore_ascii_case("application/json") {
            let e = HttpError::new(
                415,
                format!(
                    "a label change is sent as application/json, not {:?}",
                    if media.is_empty() { "none" } else { media }
                ),
            );
            tracing::warn!("sketch: refused a label change: {}", e.message);
            return error_answer(&e);
        }
        let change = serde_json::from_slice::<Change>(&request.body).map_err(|e| {
            format!("not a label change ({e}); send {{\"start\": index, \"values\": [reward or null, ...]}}")
        });
        match change.and_then(|c| store.apply(self.series, c.start, &c.values)) {
            Err(message) => {
                tracing::warn!("sketch: refused a label change: {message}");
                error_answer(&HttpError::new(400, message))
            }
            Ok(()) => match store.save(self.series) {
                Ok(()) => json_answer(200, json!({ "labelled": store.count() })),
                Err(e) => {
                    let message = format!("{e:#}; the labels are kept in memory, the page retries");
                    tracing::warn!("sketch: {message}");
                    error_answer(&HttpError::new(500, message))
                }
            },
        }
    }

    fn connection(&self, mut stream: TcpStream) {
        let _ = stream.set_write_timeout(Some(self.timeout));
        let (status, content_type, body) = match read_request(&mut stream, MAX_BODY, self.timeout) {
            Ok(request) => self.answer(&request),
            Err(e) if e.status == 0 => return,
            Err(e) => {
                tracing::warn!("sketch: refused a request: {}", e.message);
                error_answer(&e)
            }
        };
        if let Err(e) = write_response(&mut stream, status, content_type, &body) {
            tracing::warn!("sketch: a browser connection closed before its answer: {e}");
        }
    }
}

/// Serves `series` and its labels on `listener` until the process is stopped.
pub fn serve(listener: TcpListener, access: &Access, series: &Series, labels: &mut LabelStore) -> anyhow::Result<()> {
    serve_with_timeout(listener, access, series, labels, REQUEST_TIMEOUT)
}

/// [`serve`] with the page's λ slider linked to a running controller.
pub fn serve_linked(
    listener: TcpListener,
    access: &Access,
    series: &Series,
    labels: &mut LabelStore,
    slider: Option<SliderLink>,
) -> anyhow::Result<()> {
    serve_inner(listener, access, series, labels, REQUEST_TIMEOUT, slider)
}

/// [`serve`] with a given deadline per request.
pub fn serve_with_timeout(
    listener: TcpListener,
    access: &Access,
    series: &Series,
    labels: &mut LabelStore,
    timeout: Duration,
) -> anyhow::Result<()> {
    serve_inner(listener, access, series, labels, timeout, None)
}

fn serve_inner(
    listener: TcpListener,
    access: &Access,
    series: &Series,
    labels: &mut LabelStore,
    timeout: Duration,
    slider: Option<SliderLink>,
) -> anyhow::Result<()> {
    let shared = Shared {
        access,
        series,
        series_json: series.to_json(),
        labels: Mutex::new(labels),
        open: AtomicUsize::new(0),
        timeout,
        slider,
    };
    std::thread::scope(|scope| {
        for stream in listener.incoming() {
            let mut stream = match stream {
                Ok(s) => s,
                Err(e) => {
                    tracing::warn!("sketch: a connection failed: {e}");
                    continue;
                }
            };
            if shared.open.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
                shared.open.fetch_sub(1, Ordering::SeqCst);
                let _ = stream.set_write_timeout(Some(Duration::from_secs(1)));
                let e = HttpError::new(503, format!("more than {MAX_CONNECTIONS} connections at once; retry"));
                let (status, content_type, body) = error_answer(&e);
                let _ = write_response(&mut stream, status, content_type, &body);
                continue;
            }
            let shared = &shared;
            scope.spawn(move || {
                shared.connection(stream);
                shared.open.fetch_sub(1, Ordering::SeqCst);
            });
        }
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(headers: &[(&str, &str)], path: &str) -> Request {
        Request {
            method: "GET".into(),
            path: path.into(),
            query: String::new(),
            headers: headers.iter().map(|(n, v)| (n.to_string(), v.to_string())).collect(),
            body: Vec::new(),
        }
    }

    fn status(access: &Access, headers: &[(&str, &str)], path: &str) -> u16 {
        access.check(&request(headers, path)).err().map_or(200, |e| e.status)
    }

    #[test]
    fn only_this_server_its_page_and_its_token_are_accepted() {
        let a = Access::with_token("127.0.0.1:8787".parse().expect("addr"), "t0k".into());
        let t = (TOKEN_HEADER, "t0k");
        for host in ["127.0.0.1:8787", "localhost:8787", "LOCALHOST:8787", "[::1]:8787"] {
            assert_eq!(status(&a, &[("host", host), t], "/api/labels"), 200, "{host}");
            assert_eq!(status(&a, &[("host", host)], "/"), 200, "{host}");
        }
        for host in ["evil.example:8787", "127.0.0.1:8788", "127.0.0.1", "localhost", "::1:8787", "10.0.0.1:8787"] {
            assert_eq!(status(&a, &[("host", host), t], "/api/labels"), 403, "{host}");
            assert_eq!(status(&a, &[("host", host)], "/"), 403, "{host}: the page too");
        }
        assert_eq!(status(&a, &[t], "/api/labels"), 403, "no Host");
        let h = ("host", "127.0.0.1:8787");
        assert_eq!(status(&a, &[h], "/api/labels"), 403, "no token");
        assert_eq!(status(&a, &[h, (TOKEN_HEADER, "t0K")], "/api/series"), 403, "wrong token");
        assert_eq!(status(&a, &[h, t, ("origin", "http://evil.example")], "/api/labels"), 403);
        assert_eq!(status(&a, &[h, t, ("origin", "null")], "/api/labels"), 403);
        assert_eq!(status(&a, &[h, t, ("origin", "https://127.0.0.1:8787")], "/api/labels"), 403);
        assert_eq!(status(&a, &[h, t, ("origin", "http://localhost:8787")], "/api/labels"), 200);
        // bound to a LAN address: that address too; bound to all: any IP literal, no names
        let lan = Access::with_token("192.168.1.5:80".parse().expect("addr"), "t".into());
        assert_eq!(status(&lan, &[("host", "192.168.1.5:80")], "/"), 200);
        assert_eq!(status(&lan, &[("host", "192.168.1.6:80")], "/"), 403);
        let all = Access::with_token("0.0.0.0:80".parse().expect("addr"), "t".into());
        assert_eq!(status(&all, &[("host", "192.168.1.6:80")], "/"), 200);
        assert_eq!(status(&all, &[("host", "rebound.example:80")], "/"), 403);
        assert!(all.url().starts_with("http://127.0.0.1:80/?token=t"), "{}", all.url());
    }

    #[test]
    fn the_lambda_slider_is_offered_only_with_a_linked_controller() {
        let dir = tempfile::tempdir().expect("tmp");
        let series = crate::sketch::tests_support::series();
        let mut store = LabelStore::open(&dir.path().join("labels.csv"), &series).expect("store");
        let access = Access::with_token("127.0.0.1:8787".parse().expect("addr"), "t0k".into());
        let shared = |slider: Option<SliderLink>, store: &mut LabelStore| {
            let shared = Shared {
                access: &access,
                series: &series,
                series_json: series.to_json(),
                labels: Mutex::new(store),
                open: AtomicUsize::new(0),
                timeout: REQUEST_TIMEOUT,
                slider,
            };
            let headers = [("host", "127.0.0.1:8787"), (TOKEN_HEADER, "t0k")];
            let (status, _, body) = shared.answer(&request(&headers, "/api/slider"));
            let slider_json = String::from_utf8(body).expect("utf8");
            let post = Request {
                method: "POST".into(),
                body: br#"{"lambda": 1.5}"#.to_vec(),
                ..request(&headers, "/api/lambda")
            };
            let (post_status, _, post_body) = shared.answer(&post);
            (status, slider_json, post_status, String::from_utf8(post_body).expect("utf8"))
        };
        let (status, slider, post, body) = shared(None, &mut store);
        assert_eq!((status, post), (200, 409));
        assert!(slider.contains(r#""enabled":false"#), "{slider}");
        assert!(body.contains("--controller-config"), "{body}");
        // linked to a run whose controller is not there: the page says so, after the wait
        let link = SliderLink { run: format!("t{}-no-controller", std::process::id()), max_lambda: 2.5 };
        let (_, slider, post, body) = shared(Some(link), &mut store);
        assert!(slider.contains(r#""enabled":true"#) && slider.contains(r#""max":2.5"#), "{slider}");
        assert_eq!(post, 504, "{body}");
        assert!(body.contains("no controller of run"), "{body}");
    }

    #[test]
    fn tokens_are_long_and_fresh() {
        let local: SocketAddr = "127.0.0.1:1".parse().expect("addr");
        let (a, b) = (Access::new(local).expect("token"), Access::new(local).expect("token"));
        assert_eq!(a.token().len(), 64);
        assert!(a.token().bytes().all(|c| c.is_ascii_hexdigit()));
        assert_ne!(a.token(), b.token());
    }

    #[test]
    fn a_client_that_stalls_is_answered_408_and_closed() {
        use std::io::{Read, Write};
        let dir = tempfile::tempdir().expect("tmp");
        let series = Series {
            patient: "p".into(),
            minute: vec![0.0],
            cgm_mg_dl: vec![Some(100.0)],
            episode: vec![0],
            step: vec![0],
            ..Default::default()
        };
        let mut store = LabelStore::open(&dir.path().join("l.csv"), &series).expect("store");
        let listener = bind("127.0.0.1".parse().expect("ip"), 0).expect("bind");
        let local = listener.local_addr().expect("addr");
        let access = Access::with_token(local, "t".into());
        std::thread::spawn(move || {
            serve_with_timeout(listener, &access, &series, &mut store, Duration::from_millis(300))
        });
        let mut c = TcpStream::connect(local).expect("connect");
        c.write_all(b"GET /api/labels HTTP/1.1\r\nHost: 127.").expect("send");
        let mut answer = String::new();
        c.read_to_string(&mut answer).expect("closed by the server");
        assert!(answer.starts_with("HTTP/1.1 408 "), "{answer}");
    }
}
