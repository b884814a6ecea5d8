//! `trainer sketch`, the real command serving the real page:
//! - in headless Chromium (Debian's `chromium` + `chromium-driver`, driven over WebDriver):
//!   load the demo, draw a stroke across a day, check the labels file, redraw part of it,
//!   undo, erase, reload and see the curve again, then draw the TIR 2 preference over a week
//!   and train the reward model on those labels; screenshots of each step are written to
//!   `$CARGO_TARGET_TMPDIR/sketch-screenshots/`;
//! - over plain HTTP: the label API's checks, a Nightscout import served, and the bad inputs.
//!
//! Without chromedriver the browser test says so and passes, unless
//! `PAINT_BROWSER_TESTS=require` (set by `.ci/run`), where it fails.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};
mod common;
use common::ok;

fn trainer() -> Command {
    Command::new(env!("CARGO_BIN_EXE_trainer"))
}

/// A running `trainer sketch`, killed on drop.
struct Sketch {
    child: Child,
    /// The address it printed, with its token.
    url: String,
    /// `http://127.0.0.1:PORT/`.
    base: String,
    token: String,
}

impl Sketch {
    fn start(args: &[&str]) -> Sketch {
        let mut child = trainer()
            .arg("sketch")
            .args(args)
            .args(["--port", "0"])
            .stdout(Stdio::piped())
            .spawn()
            .expect("start trainer sketch");
        let mut line = String::new();
        BufReader::new(child.stdout.as_mut().expect("stdout")).read_line(&mut line).expect("read");
        let url = line
            .split_whitespace()
            .find(|w| w.starts_with("http://"))
            .unwrap_or_else(|| panic!("no address in {line:?}"))
            .to_owned();
        let (base, token) = url.split_once("?token=").unwrap_or_else(|| panic!("no token in {url}"));
        let (base, token) = (base.to_owned(), token.to_owned());
        Sketch { child, url, base, token }
    }

    fn get(&self, path: &str) -> Value {
        let text = ureq::get(&format!("{}{path}", self.base))
            .set("X-Paint-Token", &self.token)
            .call()
            .expect("get")
            .into_string()
            .expect("body");
        serde_json::from_str(&text).expect("json")
    }

    /// POSTs a label change; returns the status and the body.
    fn post(&self, body: &str) -> (u16, Value) {
        let r = ureq::post(&format!("{}api/labels", self.base))
            .set("X-Paint-Token", &self.token)
            .set("Content-Type", "application/json")
            .send_string(body);
        let response = match r {
            Ok(r) => r,
            Err(ureq::Error::Status(_, r)) => r,
            Err(e) => panic!("post: {e}"),
        };
        (response.status(), serde_json::from_str(&response.into_string().expect("body")).expect("json"))
    }

    /// Sends `head` (request line and headers, without the blank line) and `body` as they
    /// are, with a Content-Length; returns the status and the body.
    fn raw(&self, head: &str, body: &str) -> (u16, String) {
        let addr = self.base.trim_start_matches("http://").trim_end_matches('/');
        let mut stream = std::net::TcpStream::connect(addr).expect("connect");
        let request = format!("{head}\r\nContent-Length: {}\r\n\r\n{body}", body.len());
        stream.write_all(request.as_bytes()).expect("send");
        let mut answer = String::new();
        stream.read_to_string(&mut answer).expect("answer");
        let status = answer.split(' ').nth(1).and_then(|s| s.parse().ok()).unwrap_or_else(|| panic!("{answer}"));
        (status, answer.split_once("\r\n\r\n").map(|(_, b)| b.to_owned()).unwrap_or_default())
    }

    fn host(&self) -> String {
        self.base.trim_start_matches("http://").trim_end_matches('/').to_owned()
    }
}

impl Drop for Sketch {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The labels file as (episode, step) → reward.
fn labels_file(path: &Path) -> HashMap<(u32, u32), f32> {
    trainer::labels::read_labels(path, false)
        .expect("labels file")
        .into_iter()
        .map(|l| ((l.episode, l.step), l.reward))
        .collect()
}

/// A demo-like dataset of one patient (generated once per test that needs it).
fn small_dataset(dir: &Path, samples: u32) -> PathBuf {
    let out = dir.join("data");
    let o = Command::new(Path::new(env!("CARGO_BIN_EXE_trainer")).with_file_name("sim-server"))
        .args(["generate", "--patients", "adult#003", "--samples", &samples.to_string(), "--out"])
        .arg(&out)
        .output()
        .expect("sim-server generate");
    ok(&o);
    out
}

#[test]
fn label_api_checks_every_change_and_saves_at_once() {
    let dir = tempfile::tempdir().expect("tmp");
    let data = small_dataset(dir.path(), 300);
    let labels = dir.path().join("labels.csv");
    let s = Sketch::start(&["--data", data.to_str().expect("utf-8"), "--labels", labels.to_str().expect("utf-8")]);
    assert!(s.url.starts_with("http://127.0.0.1:"), "loopback by default: {}", s.url);
    assert_eq!(s.token.len(), 64, "256 bits: {}", s.url);
    let page = ureq::get(&s.url).call().expect("page").into_string().expect("html");
    assert!(page.contains("reward sketch") && page.contains("/sketch.js"));
    let series = s.get("api/series");
    assert_eq!(series["patient"], "adult#003");
    assert_eq!(series["minute"].as_array().expect("minute").len(), 300);
    assert_eq!(s.get("api/labels")["labelled"], 0);

    let (status, body) = s.post(r#"{"start": 10, "values": [0.5, -0.25, null, 1]}"#);
    assert_eq!((status, body["labelled"].as_u64()), (200, Some(3)), "{body}");
    assert_eq!(
        std::fs::read_to_string(&labels).expect("saved"),
        "patient,episode,step,reward\nadult#003,0,10,0.5\nadult#003,0,11,-0.25\nadult#003,0,13,1\n"
    );
    for (bad, why) in [
        (r#"{"start": 0, "values": [1.5]}"#, "outside [-1, 1]"),
        (r#"{"start": 299, "values": [0, 0]}"#, "outside the history"),
        (r#"{"start": 0, "values": "x"}"#, "not a label change"),
        ("not json", "not a label change"),
    ] {
        let (status, body) = s.post(bad);
        assert_eq!(status, 400, "{bad}");
        assert!(body["error"].as_str().expect("error").contains(why), "{bad}: {body}");
    }
    assert_eq!(s.get("api/labels")["labelled"], 3, "a refused change changes nothing");
    // erase one; a killed server leaves a readable file holding every acknowledged change
    s.post(r#"{"start": 11, "values": [null]}"#);
    drop(s);
    assert_eq!(labels_file(&labels).len(), 2);
    // the labels come back on restart
    let s = Sketch::start(&["--data", data.to_str().expect("utf-8"), "--labels", labels.to_str().expect("utf-8")]);
    assert_eq!(s.get("api/labels")["values"], json!([[10, 0.5], [13, 1.0]]));
}

/// The refusals of issue 15, over real HTTP: each is answered 403/415 and leaves the labels
/// file as it was.
#[test]
fn cross_site_rebinding_and_tokenless_requests_change_nothing() {
    let dir = tempfile::tempdir().expect("tmp");
    let data = small_dataset(dir.path(), 300);
    let labels = dir.path().join("labels.csv");
    let s = Sketch::start(&["--data", data.to_str().expect("utf-8"), "--labels", labels.to_str().expect("utf-8")]);
    assert_eq!(s.post(r#"{"start": 0, "values": [0.5]}"#).0, 200);
    let before = std::fs::read(&labels).expect("labels");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&labels).expect("meta").permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "labels are the owner's only");
    }
    let (host, token) = (s.host(), s.token.clone());
    let change = r#"{"start": 0, "values": [-1, -1, -1]}"#;
    let post = |headers: &str| format!("POST /api/labels HTTP/1.1\r\n{headers}");
    let ok = format!("Host: {host}\r\nX-Paint-Token: {token}\r\nContent-Type: application/json");
    for (what, head, status) in [
        (
            "cross-site, text/plain (the issue's attack)",
            post(&format!(
                "Host: {host}\r\nOrigin: http://evil.example\r\nContent-Type: text/plain\r\nX-Paint-Token: {token}"
            )),
            403,
        ),
        ("cross-site with the token", post(&format!("{ok}\r\nOrigin: http://evil.example")), 403),
        (
            "DNS rebinding: another Host",
            post(&format!(
                "Host: evil.example:{}\r\nX-Paint-Token: {token}\r\nContent-Type: application/json",
                host.rsplit(':').next().expect("port")
            )),
            403,
        ),
        ("no token", post(&format!("Host: {host}\r\nContent-Type: application/json")), 403),
        (
            "a wrong token",
            post(&format!("Host: {host}\r\nX-Paint-Token: {}\r\nContent-Type: application/json", "0".repeat(64))),
            403,
        ),
        (
            "the token in the query only",
            format!("POST /api/labels?token={token} HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json"),
            403,
        ),
        ("text/plain", post(&format!("Host: {host}\r\nX-Paint-Token: {token}\r\nContent-Type: text/plain")), 415),
        ("no content type", post(&format!("Host: {host}\r\nX-Paint-Token: {token}")), 415),
    ] {
        let (got, body) = s.raw(&head, change);
        assert_eq!(got, status, "{what}: {body}");
        assert!(body.contains("error"), "{what}: {body}");
        assert_eq!(std::fs::read(&labels).expect("labels"), before, "{what} changed the labels file");
    }
    // reading: the history needs the token and the right Host; the page does not hold data
    assert_eq!(s.raw(&format!("GET /api/series HTTP/1.1\r\nHost: {host}"), "").0, 403);
    assert_eq!(s.raw(&format!("GET /api/labels HTTP/1.1\r\nHost: evil.example\r\nX-Paint-Token: {token}"), "").0, 403);
    assert_eq!(s.raw("GET / HTTP/1.1\r\nHost: evil.example:1", "").0, 403);
    assert_eq!(s.raw(&format!("GET / HTTP/1.1\r\nHost: {host}"), "").0, 200);
    assert_eq!(
        s.raw(
            &format!(
                "GET /api/labels HTTP/1.1\r\nHost: localhost:{}\r\nX-Paint-Token: {token}",
                host.rsplit(':').next().expect("port")
            ),
            ""
        )
        .0,
        200
    );
    // the same change, sent as the page sends it, is accepted
    assert_eq!(s.raw(&post(&ok), change).0, 200);
    assert_ne!(std::fs::read(&labels).expect("labels"), before);
}

/// A client that opens a connection and stalls holds only that connection: the page's
/// requests are answered meanwhile.
#[test]
fn a_stalled_client_does_not_block_the_page() {
    let dir = tempfile::tempdir().expect("tmp");
    let data = small_dataset(dir.path(), 300);
    let labels = dir.path().join("labels.csv");
    let s = Sketch::start(&["--data", data.to_str().expect("utf-8"), "--labels", labels.to_str().expect("utf-8")]);
    let addr = s.host();
    let mut stalled: Vec<std::net::TcpStream> = (0..4)
        .map(|i| {
            let mut c = std::net::TcpStream::connect(&addr).expect("connect");
            // half a head, or a head announcing a body that never comes
            let part = if i % 2 == 0 {
                "POST /api/labels HTTP/1.1\r\nHo".to_owned()
            } else {
                format!("POST /api/labels HTTP/1.1\r\nHost: {addr}\r\nContent-Length: 100\r\n\r\n{{\"start\"")
            };
            c.write_all(part.as_bytes()).expect("send");
            c
        })
        .collect();
    assert_eq!(s.post(r#"{"start": 3, "values": [0.25]}"#).0, 200);
    assert_eq!(s.get("api/labels")["labelled"], 1);
    stalled.clear();
}

#[test]
fn bad_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().expect("tmp");
    let d = dir.path();
    let data = small_dataset(d, 100);
    let data_arg = data.to_str().expect("utf-8");
    let run = |args: &[&str]| {
        let o = trainer().arg("sketch").args(args).output().expect("run");
        assert!(!o.status.success(), "expected a failure for {args:?}");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    // a folder without a sidecar
    std::fs::create_dir_all(d.join("empty")).expect("mkdir");
    let e = run(&["--data", d.join("empty").to_str().expect("utf-8"), "--port", "0"]);
    assert!(e.contains("has no dataset.json") && e.contains("not a dataset folder"), "{e}");
    // labels of another patient, of another dataset, malformed
    let other = d.join("other.csv");
    std::fs::write(&other, "patient,episode,step,reward\nadult#001,0,0,0.5\n").expect("write");
    let e = run(&["--data", data_arg, "--labels", other.to_str().expect("utf-8"), "--port", "0"]);
    assert!(e.contains("labels for patient 'adult#001'") && e.contains("adult#003"), "{e}");
    std::fs::write(&other, "patient,episode,step,reward\nadult#003,0,5000,0.5\n").expect("write");
    let e = run(&["--data", data_arg, "--labels", other.to_str().expect("utf-8"), "--port", "0"]);
    assert!(e.contains("step 5000 is not a sample") && e.contains("another dataset"), "{e}");
    std::fs::write(&other, "patient,episode,step,reward\nadult#003,0,1,lots\n").expect("write");
    let e = run(&["--data", data_arg, "--labels", other.to_str().expect("utf-8"), "--port", "0"]);
    assert!(e.contains("line 2") && e.contains("not a number"), "{e}");
    // a port in use
    let busy = TcpListener::bind("127.0.0.1:0").expect("bind");
    let port = busy.local_addr().expect("addr").port().to_string();
    let e = run(&["--data", data_arg, "--labels", d.join("l.csv").to_str().expect("utf-8"), "--port", &port]);
    assert!(e.contains(&format!("port {port} on 127.0.0.1 is in use")) && e.contains("--port 0"), "{e}");
    // a malformed Nightscout record
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/nightscout");
    let e = run(&["--nightscout", fixtures.join("entries-malformed.json").to_str().expect("utf-8"), "--port", "0"]);
    assert!(e.contains("record 1") && e.contains("fix or delete"), "{e}");
}

#[test]
fn nightscout_records_are_served_with_utc_times_and_gaps() {
    let dir = tempfile::tempdir().expect("tmp");
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/nightscout");
    let labels = dir.path().join("ns-labels.csv");
    let s = Sketch::start(&[
        "--nightscout",
        fixtures.join("entries-mgdl.json").to_str().expect("utf-8"),
        "--treatments",
        fixtures.join("treatments.json").to_str().expect("utf-8"),
        "--patient",
        "me",
        "--labels",
        labels.to_str().expect("utf-8"),
    ]);
    let series = s.get("api/series");
    assert_eq!(series["start_utc_ms"], 1_709_287_200_000_i64);
    assert_eq!(series["cgm"][30], Value::Null, "the sensor gap is served as a gap");
    assert_eq!(series["bolus_u"][10], 5.0);
    let (status, body) = s.post(r#"{"start": 30, "values": [0.5]}"#);
    assert_eq!(status, 400, "a gap cannot be labelled: {body}");
    let (status, _) = s.post(r#"{"start": 0, "values": [0.5, 0.75]}"#);
    assert_eq!(status, 200);
    assert_eq!(
        std::fs::read_to_string(&labels).expect("saved"),
        "patient,episode,step,time,reward\nme,0,0,2024-03-01T10:00:00Z,0.5\nme,0,1,2024-03-01T10:03:00Z,0.75\n"
    );
}

// ------------------------------------------------------------------ browser

/// A chromedriver process with one headless Chromium session.
struct Browser {
    driver: Child,
    base: String,
    shots: PathBuf,
    shot: usize,
}

impl Browser {
    fn start(profile: &Path) -> Option<Browser> {
        let driver =
            ["/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver"].into_iter().find(|p| Path::new(p).exists());
        let chromium = ["/usr/bin/chromium", "/usr/bin/chromium-browser"].into_iter().find(|p| Path::new(p).exists());
        let (Some(driver), Some(chromium)) = (driver, chromium) else {
            let msg = "the browser test needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver; .ci/run installs them)";
            if std::env::var("PAINT_BROWSER_TESTS").as_deref() == Ok("require") {
                panic!("{msg}");
            }
            eprintln!("SKIPPED: {msg}");
            return None;
        };
        let port = TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("addr").port();
        let driver = Command::new(driver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromedriver");
        let shots = Path::new(env!("CARGO_TARGET_TMPDIR")).join("sketch-screenshots");
        std::fs::create_dir_all(&shots).expect("screenshots folder");
        let mut b = Browser { driver, base: format!("http://127.0.0.1:{port}"), shots, shot: 0 };
        let t = Instant::now();
        while ureq::get(&format!("{}/status", b.base)).call().is_err() {
            assert!(t.elapsed() < Duration::from_secs(30), "chromedriver did not start");
            std::thread::sleep(Duration::from_millis(100));
        }
        let caps = json!({"capabilities": {"alwaysMatch": {"browserName": "chrome", "goog:chromeOptions": {
            "binary": chromium,
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                     "--disable-background-networking", "--disable-component-update", "--disable-sync",
                     "--disable-dev-shm-usage", "--window-size=1400,1000", "--force-device-scale-factor=1",
                     format!("--user-data-dir={}", profile.display())]}}}});
        let session = b.call("POST", "/session", caps);
        let id = session["sessionId"].as_str().expect("session id").to_owned();
        b.base = format!("{}/session/{id}", b.base);
        Some(b)
    }

    fn call(&self, method: &str, path: &str, body: Value) -> Value {
        let url = format!("{}{path}", self.base);
        let r = match method {
            "GET" => ureq::get(&url).call(),
            "DELETE" => ureq::delete(&url).call(),
            _ => ureq::post(&url).set("Content-Type", "application/json").send_string(&body.to_string()),
        };
        let text = match r {
            Ok(r) => r.into_string().expect("body"),
            Err(ureq::Error::Status(code, r)) => {
                panic!("webdriver {method} {path}: {code} {}", r.into_string().unwrap_or_default())
            }
            Err(e) => panic!("webdriver {method} {path}: {e}"),
        };
        let v: Value = serde_json::from_str(&text).expect("webdriver json");
        v.get("value").cloned().unwrap_or(v)
    }

    fn js(&self, script: &str, args: Value) -> Value {
        self.call("POST", "/execute/sync", json!({"script": script, "args": args}))
    }

    fn wait(&self, what: &str, script: &str) {
        let t = Instant::now();
        while self.js(script, json!([])) != json!(true) {
            assert!(t.elapsed() < Duration::from_secs(60), "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn open(&self, url: &str) {
        self.call("POST", "/url", json!({ "url": url }));
        self.wait("the page", "return document.body.dataset.ready === '1'");
    }

    fn click(&self, css: &str) {
        let e = self.call("POST", "/element", json!({"using": "css selector", "value": css}));
        let id = e.as_object().and_then(|o| o.values().next()).and_then(Value::as_str).expect("element").to_owned();
        self.call("POST", &format!("/element/{id}/click"), json!({}));
    }

    /// Presses the mouse at the first point, moves through the others, releases at the last;
    /// then waits until the page has no change waiting for the server.
    fn stroke(&self, points: &[(f64, f64)]) {
        let mut actions = Vec::with_capacity(points.len() + 2);
        let at = |&(x, y): &(f64, f64)| json!({"type": "pointerMove", "duration": 0, "origin": "viewport", "x": x.round() as i64, "y": y.round() as i64});
        actions.push(at(&points[0]));
        actions.push(json!({"type": "pointerDown", "button": 0}));
        actions.extend(points[1..].iter().map(at));
        actions.push(json!({"type": "pointerUp", "button": 0}));
        let body = json!({"actions": [{"type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"}, "actions": actions}]});
        self.call("POST", "/actions", body);
        self.call("DELETE", "/actions", json!({}));
        self.settle();
    }

    fn settle(&self) {
        self.wait(
            "the labels to be saved",
            "return document.body.dataset.pending === '0' && !sketch.state.sending && !sketch.state.stroke",
        );
    }

    /// Page coordinates of (minute, reward) in the reward lane, for many points at once.
    /// The first and last point are extended by a minute (a third of a step) so that pixel
    /// rounding cannot leave the end samples out.
    fn points(&self, tv: &[(f64, f64)]) -> Vec<(f64, f64)> {
        let mut tv = tv.to_vec();
        let (first, last) = (tv[0], tv[tv.len() - 1]);
        tv.insert(0, (first.0 - 1.0, first.1));
        tv.push((last.0 + 1.0, last.1));
        let v = self.js("return arguments[0].map(([t, v]) => sketch.point('reward', t, v));", json!([tv]));
        v.as_array()
            .expect("points")
            .iter()
            .map(|p| (p["x"].as_f64().expect("x"), p["y"].as_f64().expect("y")))
            .collect()
    }

    fn view(&self) -> (f64, f64) {
        let v = self.js("return sketch.view();", json!([]));
        (v["t0"].as_f64().expect("t0"), v["t1"].as_f64().expect("t1"))
    }

    fn screenshot(&mut self, name: &str) {
        use base64::Engine;
        let b64 = self.call("GET", "/screenshot", json!({}));
        let png = base64::engine::general_purpose::STANDARD.decode(b64.as_str().expect("base64")).expect("png");
        self.shot += 1;
        let path = self.shots.join(format!("{:02}-{name}.png", self.shot));
        std::fs::write(&path, png).expect("write screenshot");
        eprintln!("screenshot: {}", path.display());
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = ureq::delete(&self.base).call();
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

/// TIR 2 drawn at ±0.8: +0.8 for 70 < g < 180, −0.8 outside.
fn tir2(g: f64) -> f64 {
    if g > 70.0 && g < 180.0 {
        0.8
    } else {
        -0.8
    }
}

#[test]
fn sketching_in_headless_chromium() {
    let dir = tempfile::tempdir().expect("tmp");
    let Some(mut b) = Browser::start(&dir.path().join("chromium-profile")) else { return };
    let demo = dir.path().join("demo");
    let labels = demo.join("labels.csv");
    let s = Sketch::start(&["--demo-dir", demo.to_str().expect("utf-8")]);
    let series = s.get("api/series");
    let minute: Vec<f64> =
        series["minute"].as_array().expect("minute").iter().map(|v| v.as_f64().expect("m")).collect();
    let cgm: Vec<f64> = series["cgm"].as_array().expect("cgm").iter().map(|v| v.as_f64().expect("cgm")).collect();
    let key =
        |i: usize| (series["episode"][i].as_u64().expect("e") as u32, series["step"][i].as_u64().expect("s") as u32);
    assert_eq!(minute.len(), 21 * 480, "the demo is three weeks");

    b.open(&s.url);
    b.screenshot("loaded");
    let (t0, t1) = b.view();
    assert_eq!((t0, t1), (0.0, 1440.0), "the page opens on the first day");

    // 1. a stroke across the first day, following TIR 2
    let day: Vec<usize> = (0..minute.len()).filter(|&i| minute[i] >= t0 && minute[i] < t1).collect();
    let tv: Vec<(f64, f64)> = day.iter().map(|&i| (minute[i], tir2(cgm[i]))).collect();
    b.stroke(&b.points(&tv));
    b.screenshot("stroke-across-day-1");
    let drawn = labels_file(&labels);
    assert_eq!(drawn.len(), day.len(), "every sample of the day is labelled, nothing else");
    for &i in &day {
        let v = f64::from(drawn[&key(i)]);
        let want = tir2(cgm[i]);
        assert!(v.signum() == want.signum(), "sample {i}: drew {want}, file holds {v}");
        let steady = (i == 0 || tir2(cgm[i - 1]) == want) && tir2(cgm[i + 1]) == want;
        assert!(!steady || (v - want).abs() < 0.03, "sample {i}: drew {want}, file holds {v}");
    }

    // 2. redraw hours 5–10 flat at −0.3: that stretch is replaced, the rest kept
    let part: Vec<usize> = day[100..200].to_vec();
    b.stroke(&b.points(&[(minute[part[0]], -0.3), (minute[part[99]], -0.3)]));
    b.screenshot("redrawn-part");
    let redrawn = labels_file(&labels);
    assert_eq!(redrawn.len(), day.len());
    for &i in &day {
        let v = redrawn[&key(i)];
        if part.contains(&i) {
            assert!((v + 0.3).abs() < 0.02, "sample {i} holds {v}, redrawn at -0.3");
        } else {
            assert_eq!(v, drawn[&key(i)], "sample {i} outside the redrawn part changed");
        }
    }

    // 3. undo brings the first stroke back; the eraser removes a stretch; undo restores it
    b.click("#undo");
    b.settle();
    assert_eq!(labels_file(&labels), drawn);
    b.click("#tool-erase");
    b.stroke(&b.points(&[(minute[day[300]], 0.0), (minute[day[319]], 0.0)]));
    let erased = labels_file(&labels);
    assert_eq!(erased.len(), day.len() - 20);
    assert!((300..320).all(|k| !erased.contains_key(&key(day[k]))));
    b.screenshot("erased");
    b.click("#undo");
    b.settle();
    assert_eq!(labels_file(&labels), drawn);
    b.click("#tool-draw");

    // 4. reload: the page shows the saved curve again
    b.open(&s.url);
    let shown = b.js("return sketch.labels();", json!([]));
    let shown = shown.as_array().expect("labels");
    for (i, v) in shown.iter().enumerate() {
        assert_eq!(v.as_f64().map(|v| v as f32), drawn.get(&key(i)).copied(), "sample {i} after the reload");
    }
    b.screenshot("reloaded");

    // 5. TIR 2 over days 2–7, a day at a time (▶), then the week overview
    for _ in 1..7 {
        b.click("#pan-right");
        let (t0, t1) = b.view();
        let tv: Vec<(f64, f64)> = (0..minute.len())
            .filter(|&i| minute[i] >= t0 && minute[i] < t1)
            .map(|i| (minute[i], tir2(cgm[i])))
            .collect();
        assert_eq!(tv.len(), 480);
        b.stroke(&b.points(&tv));
    }
    b.click("#view-week");
    assert_eq!(b.view(), (8640.0, 8640.0 + 7.0 * 1440.0), "the week from the day in view");
    b.click("#view-all");
    b.screenshot("three-weeks-one-labelled");
    let week = labels_file(&labels);
    assert_eq!(week.len(), 7 * 480);
    drop(b);
    drop(s);

    // 6. the sketched labels train the reward model; its labels of the two unlabelled weeks
    //    agree in sign with TIR 2
    let config = dir.path().join("rm.toml");
    std::fs::write(
        &config,
        "profile = \"quick\"\n[reward_model]\nhidden = [64, 64, 64]\nlr = 1e-3\nmax_epochs = 40\npatience = 8\n",
    )
    .expect("config");
    let data = demo.join("data");
    let o = trainer()
        .args(["train-reward", "--patient", "adult#003", "--data"])
        .arg(&data)
        .arg("--labels")
        .arg(&labels)
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(dir.path().join("rm"))
        .output()
        .expect("train-reward");
    ok(&o);
    let model = trainer::learn::RewardModel::load(&dir.path().join("rm")).expect("reward model");
    // its weights also as safetensors in torch's layout, the same numbers as reward_model.bin
    let rm = dir.path().join("rm");
    let tensors = std::fs::read(rm.join(trainer::learn::reward_model::TENSORS_FILE)).expect("reward_model.safetensors");
    let from_tensors = controller::torch::read_network(&tensors, "", &model.meta.layers).expect("torch layout");
    let from_bin =
        controller::checkpoint::read_layers(&rm.join(trainer::learn::reward_model::WEIGHTS_FILE), &model.meta.layers)
            .expect("reward_model.bin");
    assert_eq!(from_tensors, from_bin);
    let t = trainer::data::load_patient(&data, "adult#003").expect("dataset");
    let predicted = model.label_all(&t).expect("labels");
    let (mut agree, mut held_out, mut outside, mut outside_agree) = (0, 0, 0, 0);
    for (r, &p) in predicted.iter().enumerate() {
        if week.contains_key(&(t.episode[r], t.step[r])) {
            continue;
        }
        let want = tir2(f64::from(t.state[r][0]));
        held_out += 1;
        let same = f64::from(p).signum() == want.signum();
        agree += usize::from(same);
        if want < 0.0 {
            outside += 1;
            outside_agree += usize::from(same);
        }
    }
    let share = agree as f64 / held_out as f64;
    eprintln!(
        "reward model from sketched TIR 2 labels: sign agrees on {agree} of {held_out} held-out samples ({:.1} %); outside 70–180: {outside_agree} of {outside}",
        100.0 * share
    );
    assert!(share >= 0.9, "sign agreement {share:.3} < 0.9");
}
