//! The sketch page's web server (loopback by default): the page and its script, compiled in
//! (`index.html`, `sketch.js`), the series as JSON, and the label changes, each checked and
//! saved before the answer.
//!
//! Endpoints: `GET /` (page), `GET /sketch.js`, `GET /api/series` (the history as JSON
//! arrays), `GET /api/labels` (`{"values": [[index, reward], …]}`), `POST /api/labels`
//! (`{"start": i, "values": [reward or null, …]}`: samples `i…` set, `null` erases).

use std::io::Read;
use std::net::{IpAddr, SocketAddr, TcpListener};

use serde_json::json;

use crate::sketch::series::Series;
use crate::sketch::store::LabelStore;

const PAGE: &str = include_str!("index.html");
const SCRIPT: &str = include_str!("sketch.js");
/// Largest request body accepted (a stroke over 100,000 samples is ≈ 1 MB of JSON).
const MAX_BODY: usize = 32 << 20;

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

#[derive(serde::Deserialize)]
struct Change {
    start: usize,
    values: Vec<Option<f32>>,
}

fn respond(request: tiny_http::Request, status: u16, content_type: &str, body: String) {
    let header = tiny_http::Header::from_bytes("Content-Type", content_type).expect("static header");
    let no_cache = tiny_http::Header::from_bytes("Cache-Control", "no-store").expect("static header");
    let response =
        tiny_http::Response::from_string(body).with_status_code(status).with_header(header).with_header(no_cache);
    if let Err(e) = request.respond(response) {
        eprintln!("sketch: a browser connection closed before its answer: {e}");
    }
}

fn error_json(message: &str) -> String {
    json!({ "error": message }).to_string()
}

/// Serves `series` and its labels on `listener` until the process is stopped.
pub fn serve(listener: TcpListener, series: &Series, labels: &mut LabelStore) -> anyhow::Result<()> {
    let server = tiny_http::Server::from_listener(listener, None)
        .map_err(|e| anyhow::anyhow!("starting the web server: {e}"))?;
    let series_json = series.to_json();
    for mut request in server.incoming_requests() {
        let url = request.url().split('?').next().unwrap_or("").to_owned();
        let method = request.method().clone();
        use tiny_http::Method::{Get, Post};
        match (method, url.as_str()) {
            (Get, "/") | (Get, "/index.html") => respond(request, 200, "text/html; charset=utf-8", PAGE.to_owned()),
            (Get, "/sketch.js") => respond(request, 200, "text/javascript; charset=utf-8", SCRIPT.to_owned()),
            (Get, "/api/series") => respond(request, 200, "application/json", series_json.clone()),
            (Get, "/api/labels") => {
                let values: Vec<(usize, f32)> =
                    labels.values().iter().enumerate().filter_map(|(i, v)| v.map(|v| (i, v))).collect();
                let body =
                    json!({ "values": values, "labelled": values.len(), "file": labels.path().display().to_string() });
                respond(request, 200, "application/json", body.to_string());
            }
            (Post, "/api/labels") => {
                let mut body = Vec::new();
                let read = request.as_reader().take(MAX_BODY as u64 + 1).read_to_end(&mut body);
                let change = match read {
                    Err(e) => Err(format!("reading the request: {e}")),
                    Ok(_) if body.len() > MAX_BODY => Err("the change is larger than 32 MB; send it in parts".into()),
                    Ok(_) => serde_json::from_slice::<Change>(&body).map_err(|e| {
                        format!(
                            "not a label change ({e}); send {{\"start\": index, \"values\": [reward or null, ...]}}"
                        )
                    }),
                };
                match change.and_then(|c| labels.apply(series, c.start, &c.values)) {
                    Err(message) => {
                        eprintln!("sketch: refused a label change: {message}");
                        respond(request, 400, "application/json", error_json(&message));
                    }
                    Ok(()) => match labels.save(series) {
                        Ok(()) => {
                            let body = json!({ "labelled": labels.count() }).to_string();
                            respond(request, 200, "application/json", body);
                        }
                        Err(e) => {
                            let message = format!("{e:#}; the labels are kept in memory, the page retries");
                            eprintln!("sketch: {message}");
                            respond(request, 500, "application/json", error_json(&message));
                        }
                    },
                }
            }
            _ => respond(request, 404, "text/plain", format!("no page {url}")),
        }
    }
    Ok(())
}
