//! `trainer sketch`: the reward-sketching tool (paper §"Reward Sketching for Preference
//! Labelling", SPEC §6). A local web page shows a glucose history (CGM with carbs, basal and
//! bolus insulin) above a reward lane where the user draws a curve in [−1, 1]; every change
//! is sent to this server, which keeps the labels in memory and rewrites the labels file
//! atomically after each one, so a closed tab or a killed server loses at most the stroke in
//! flight. The page and its script are compiled in (`sketch/index.html`, `sketch/sketch.js`).
//!
//! Endpoints: `GET /` (page), `GET /sketch.js`, `GET /api/series` (the history as JSON
//! arrays), `GET /api/labels` (`{"values": [[index, reward], …]}`), `POST /api/labels`
//! (`{"start": i, "values": [reward or null, …]}`: samples `i…` set, `null` erases).

use std::collections::HashMap;
use std::io::Read;
use std::net::{IpAddr, SocketAddr, TcpListener};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde_json::json;

use crate::dataset::load_patient;
use crate::labels_file::read_labels;
use crate::nightscout::{format_iso_utc, Import};

const PAGE: &str = include_str!("sketch/index.html");
const SCRIPT: &str = include_str!("sketch/sketch.js");
/// Largest request body accepted (a stroke over 100,000 samples is ≈ 1 MB of JSON).
const MAX_BODY: usize = 32 << 20;
/// The demo: three weeks of the PID demonstrator on this patient.
pub const DEMO_PATIENT: &str = "adult#003";
/// The demo's length: 21 days of 3-minute steps.
pub const DEMO_SAMPLES: u64 = 21 * 480;

/// A glucose history as the page shows it: one entry per sample, in time order.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Patient name (written into every label row).
    pub patient: String,
    /// Where it came from, for the page's title and messages.
    pub source: String,
    /// UTC epoch ms of minute 0 for imported records; `None` for simulated datasets (their
    /// clock is day and time of day).
    pub start_utc_ms: Option<i64>,
    /// Minutes since the first sample (episodes of a dataset follow one another).
    pub minute: Vec<f64>,
    /// CGM at the sample, mg/dL (the state's g_t); `None` in a gap (cannot be labelled).
    pub cgm_mg_dl: Vec<Option<f32>>,
    /// Basal rate, U/h; `None` where unknown.
    pub basal_u_per_h: Vec<Option<f32>>,
    /// Bolus during the step, U.
    pub bolus_u: Vec<f32>,
    /// Carbohydrate during the step, g.
    pub carbs_g: Vec<f32>,
    /// Episode of each sample (0 for imported records).
    pub episode: Vec<u32>,
    /// Step of each sample within its episode (the grid index for imported records).
    pub step: Vec<u32>,
    /// A command that trains the reward model on these labels, shown to the user.
    pub train_hint: Option<String>,
}

impl Series {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.minute.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.minute.is_empty()
    }

    /// One patient of a dataset folder (`patient` may be omitted when it holds one).
    pub fn from_dataset(dir: &Path, patient: Option<&str>) -> anyhow::Result<Self> {
        let sidecar = crate::dataset::load_sidecar(dir)?;
        let names: Vec<&str> = sidecar.patients.iter().map(|p| p.patient.as_str()).collect();
        let patient = match (patient, names.as_slice()) {
            (Some(p), _) => p.to_owned(),
            (None, [only]) => (*only).to_owned(),
            (None, _) => bail!(
                "{} holds {} patients ({}); choose one with --patient",
                dir.display(),
                names.len(),
                names.join(", ")
            ),
        };
        let t = load_patient(dir, &patient)?;
        if t.is_empty() {
            bail!("{}: no samples for {}", t.file.display(), t.patient);
        }
        let mut minute = Vec::with_capacity(t.len());
        let mut offset = 0.0;
        for r in 0..t.len() {
            if r > 0 && t.episode[r] != t.episode[r - 1] {
                offset = minute[r - 1] + 3.0 - 3.0 * f64::from(t.step[r]);
            }
            minute.push(offset + 3.0 * f64::from(t.step[r]));
        }
        Ok(Self {
            source: format!("{} ({} samples of dataset {})", t.patient, t.len(), dir.display()),
            start_utc_ms: None,
            minute,
            cgm_mg_dl: t.state.iter().map(|s| Some(s[0])).collect(),
            basal_u_per_h: t.action.iter().map(|&a| Some(a * 60.0)).collect(),
            bolus_u: t.bolus_u.clone(),
            carbs_g: t.carbs_g.clone(),
            episode: t.episode.clone(),
            step: t.step.clone(),
            train_hint: Some(format!(
                "trainer train-reward --data {} --patient {} --labels LABELS --out reward-model",
                dir.display(),
                t.patient
            )),
            patient: t.patient,
        })
    }

    /// Records imported from Nightscout, one sample per grid time (gaps included, unlabellable).
    pub fn from_import(import: &Import, patient: &str, source: String) -> Self {
        let n = import.len();
        Self {
            patient: patient.to_owned(),
            source,
            start_utc_ms: Some(import.start_ms),
            minute: (0..n).map(|k| 3.0 * k as f64).collect(),
            cgm_mg_dl: import.cgm_mg_dl.clone(),
            basal_u_per_h: import.basal_u_per_h.clone(),
            bolus_u: import.bolus_u.clone(),
            carbs_g: import.carbs_g.clone(),
            episode: vec![0; n],
            step: (0..n as u32).collect(),
            train_hint: None,
        }
    }

    /// UTC time of sample `i` (imported records only).
    pub fn utc(&self, i: usize) -> Option<String> {
        self.start_utc_ms.map(|t0| format_iso_utc(t0 + (self.minute[i] * 60_000.0).round() as i64))
    }

    /// The page's view of the series.
    pub fn to_json(&self) -> String {
        json!({
            "patient": self.patient,
            "source": self.source,
            "start_utc_ms": self.start_utc_ms,
            "step_min": 3,
            "minute": self.minute,
            "cgm": self.cgm_mg_dl,
            "basal_u_per_h": self.basal_u_per_h,
            "bolus_u": self.bolus_u,
            "carbs_g": self.carbs_g,
            "episode": self.episode,
            "step": self.step,
            "train_hint": self.train_hint,
        })
        .to_string()
    }
}

/// The labels being drawn, one optional reward per sample, and the file they live in.
#[derive(Debug)]
pub struct LabelStore {
    path: PathBuf,
    values: Vec<Option<f32>>,
}

impl LabelStore {
    /// Opens `path` for `series`: an existing file is read back (and must belong to this
    /// patient and these samples); a missing one starts empty.
    pub fn open(path: &Path, series: &Series) -> anyhow::Result<Self> {
        let mut values = vec![None; series.len()];
        if path.exists() {
            let index: HashMap<(u32, u32), usize> =
                series.episode.iter().zip(&series.step).enumerate().map(|(i, (&e, &s))| ((e, s), i)).collect();
            let times = read_times(path)?;
            for (row, l) in read_labels(path, false)?.into_iter().enumerate() {
                let line = row + 2;
                if l.patient != series.patient {
                    bail!(
                        "{}, line {line}: labels for patient '{}', but this is {}'s history; pass another --labels file",
                        path.display(),
                        l.patient,
                        series.patient
                    );
                }
                let i = index.get(&(l.episode, l.step)).copied().filter(|&i| match (&times, series.utc(i)) {
                    (Some(t), Some(u)) => t[row] == u,
                    (None, None) => true,
                    _ => false,
                });
                let Some(i) = i else {
                    bail!(
                        "{}, line {line}: episode {} step {} is not a sample of {}; the labels belong to another dataset or import; pass another --labels file",
                        path.display(),
                        l.episode,
                        l.step,
                        series.source
                    );
                };
                if series.cgm_mg_dl[i].is_none() {
                    bail!("{}, line {line}: a label in a CGM gap; labels need a glucose reading", path.display());
                }
                values[i] = Some(l.reward);
            }
        } else if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        Ok(Self { path: path.to_path_buf(), values })
    }

    /// Labelled samples.
    pub fn count(&self) -> usize {
        self.values.iter().filter(|v| v.is_some()).count()
    }

    /// The label of each sample.
    pub fn values(&self) -> &[Option<f32>] {
        &self.values
    }

    /// Sets samples `start…` (`None` erases); checks everything before changing anything.
    pub fn apply(&mut self, series: &Series, start: usize, values: &[Option<f32>]) -> Result<(), String> {
        let end = start.checked_add(values.len()).filter(|&e| e <= self.values.len()).ok_or_else(|| {
            format!(
                "samples {start}..{} are outside the history of {} samples",
                start + values.len(),
                self.values.len()
            )
        })?;
        for (k, v) in values.iter().enumerate() {
            if let Some(v) = v {
                if !v.is_finite() || !(-1.0..=1.0).contains(v) {
                    return Err(format!("sample {}: reward {v} is outside [-1, 1]", start + k));
                }
                if series.cgm_mg_dl[start + k].is_none() {
                    return Err(format!("sample {}: a CGM gap cannot be labelled", start + k));
                }
            }
        }
        self.values[start..end].copy_from_slice(values);
        Ok(())
    }

    /// Writes the labels file atomically: `patient,episode,step,reward` for datasets,
    /// `patient,episode,step,time,reward` (UTC) for imported records; unlabelled samples absent.
    pub fn save(&self, series: &Series) -> anyhow::Result<()> {
        let timed = series.start_utc_ms.is_some();
        let mut text =
            String::from(if timed { "patient,episode,step,time,reward\n" } else { "patient,episode,step,reward\n" });
        for (i, v) in self.values.iter().enumerate() {
            if let Some(v) = v {
                let time = series.utc(i).map(|t| format!("{t},")).unwrap_or_default();
                text.push_str(&format!("{},{},{},{time}{v}\n", series.patient, series.episode[i], series.step[i]));
            }
        }
        sim_server::dataset::write_atomically(&self.path, text.as_bytes())
            .with_context(|| format!("saving the labels to {}", self.path.display()))
    }
}

/// The `time` column of a labels file, if it has one.
fn read_times(path: &Path) -> anyhow::Result<Option<Vec<String>>> {
    let mut rdr = csv::Reader::from_path(path).with_context(|| format!("opening {}", path.display()))?;
    let Some(col) = rdr.headers()?.iter().position(|h| h == "time") else {
        return Ok(None);
    };
    let mut out = Vec::new();
    for r in rdr.records() {
        out.push(r.with_context(|| format!("reading {}", path.display()))?.get(col).unwrap_or("").trim().to_owned());
    }
    Ok(Some(out))
}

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
                    json!({ "values": values, "labelled": values.len(), "file": labels.path.display().to_string() });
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

/// Generates the demo (three weeks of the PID demonstrator on [`DEMO_PATIENT`], seed 0)
/// into `dir`, the same bytes every time.
pub fn write_demo(dir: &Path) -> anyhow::Result<()> {
    let catalog = sim_server::Catalog::embedded();
    crate::train::generate_demonstrator_data(&catalog, DEMO_PATIENT, DEMO_SAMPLES, 0, dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series() -> Series {
        Series {
            patient: "p".into(),
            source: "test".into(),
            minute: vec![0.0, 3.0, 6.0],
            cgm_mg_dl: vec![Some(100.0), None, Some(120.0)],
            basal_u_per_h: vec![Some(1.0); 3],
            bolus_u: vec![0.0; 3],
            carbs_g: vec![0.0; 3],
            episode: vec![0; 3],
            step: vec![0, 1, 2],
            ..Default::default()
        }
    }

    #[test]
    fn changes_are_checked_saved_and_read_back() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("sub/labels.csv");
        let s = series();
        let mut store = LabelStore::open(&path, &s).expect("open");
        assert!(store.apply(&s, 0, &[Some(0.5), None, Some(-1.0)]).is_ok());
        assert!(store.apply(&s, 2, &[Some(0.5), Some(0.5)]).expect_err("past the end").contains("outside the history"));
        assert!(store.apply(&s, 0, &[Some(1.5)]).expect_err("range").contains("outside [-1, 1]"));
        assert!(store.apply(&s, 1, &[Some(0.1)]).expect_err("gap").contains("CGM gap"));
        store.save(&s).expect("save");
        assert_eq!(std::fs::read_to_string(&path).expect("read"), "patient,episode,step,reward\np,0,0,0.5\np,0,2,-1\n");
        let back = LabelStore::open(&path, &s).expect("reopen");
        assert_eq!(back.values(), &[Some(0.5), None, Some(-1.0)]);
        // another patient's file, or another dataset's, is refused
        let other = Series { patient: "q".into(), ..series() };
        let e = format!("{:#}", LabelStore::open(&path, &other).expect_err("patient"));
        assert!(e.contains("labels for patient 'p'") && e.contains("--labels"), "{e}");
        let shorter = Series { step: vec![5, 6, 7], ..series() };
        let e = format!("{:#}", LabelStore::open(&path, &shorter).expect_err("dataset"));
        assert!(e.contains("line 2") && e.contains("another dataset"), "{e}");
    }

    #[test]
    fn imported_records_keep_their_utc_times() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("labels.csv");
        let s = Series { start_utc_ms: Some(1_709_287_200_000), ..series() };
        let mut store = LabelStore::open(&path, &s).expect("open");
        store.apply(&s, 2, &[Some(0.25)]).expect("apply");
        store.save(&s).expect("save");
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(text, "patient,episode,step,time,reward\np,0,2,2024-03-01T10:06:00Z,0.25\n");
        assert_eq!(LabelStore::open(&path, &s).expect("reopen").count(), 1);
        let shifted = Series { start_utc_ms: Some(1_709_287_200_000 + 86_400_000), ..series() };
        assert!(format!("{:#}", LabelStore::open(&path, &shifted).expect_err("other import"))
            .contains("another dataset or import"));
    }
}
