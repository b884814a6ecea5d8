//! Fuzzing on stable Rust: every parser of outside input, fed seeded mutations of valid
//! inputs made by the project's own writers (so the seeds follow the formats as they
//! change), must either parse or refuse with an error naming the file — never panic, hang
//! or allocate without bound. `cargo test -p benches --test fuzz` runs a bounded number of
//! cases per target; `benches/fuzz.sh` (the `fuzz` binary) a long campaign.
//!
//! Hangs: a watchdog aborts the process, naming the target and writing the input, when one
//! case runs longer than [`CASE_LIMIT`]. Unbounded allocation: the runner caps the
//! process's address space (`RLIMIT_AS`), so an allocation sized by a length field fails
//! the run instead of exhausting the machine.

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The longest one case may run before the watchdog calls it a hang.
pub const CASE_LIMIT: Duration = Duration::from_secs(20);

/// What a target did with an input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Parsed (or validated) without error.
    Parsed,
    /// Refused with this message.
    Refused(String),
}

/// Feeds a target one input inside a scratch folder of its own.
pub type RunCase = Box<dyn Fn(&Path, &[u8]) -> Outcome + Sync + Send>;

/// A fuzz target: its seeds and the function that feeds it one input.
pub struct Target {
    /// The target's name (`--target`).
    pub name: &'static str,
    /// Valid inputs the mutations start from.
    pub seeds: Vec<Vec<u8>>,
    /// Runs the parser on one input inside a scratch folder of its own.
    pub run: RunCase,
    /// A refusal must contain this (the file's name), or the case fails.
    pub must_name: &'static str,
}

/// A campaign's figures for one target.
#[derive(Debug, Clone, Default)]
pub struct Report {
    /// Cases run.
    pub cases: u64,
    /// Inputs that parsed.
    pub parsed: u64,
    /// Inputs refused with an error.
    pub refused: u64,
    /// Panics and refusals that do not name the file: (input, what happened).
    pub failures: Vec<(Vec<u8>, String)>,
    /// The longest case.
    pub slowest: Duration,
}

/// splitmix64: a small seeded generator, the same numbers on every machine.
pub struct Rng(u64);

impl Rng {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Rng(seed ^ 0x9e37_79b9_7f4a_7c15)
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }
}

const TOKENS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e309",
    "-1e309",
    "4294967296",
    "18446744073709551616",
    "99999999999999999999",
    "0.5",
    "\"\"",
    "null",
    "true",
    ",",
    ",,",
    "\n",
    "\r\n",
    "\"",
    "{}",
    "[]",
    "[",
    "{",
    "}",
    "]",
    ":",
    "=",
    "#",
    "\u{feff}",
    "é",
    "\u{0}",
    "   ",
    "1,",
    "adult#003",
    "child#004",
    "=[",
    "9e99",
];
const BYTES: &[u8] = b",\n\r\"-+.e0123456789{}[]:=# \t\x00\xff";

/// One mutation of `input` (`pool`: the target's seeds, for splicing).
pub fn mutate(rng: &mut Rng, input: &mut Vec<u8>, pool: &[Vec<u8>]) {
    let len = input.len();
    let at = |rng: &mut Rng| rng.below(len + 1);
    match rng.below(9) {
        0 if len > 0 => {
            let i = rng.below(len);
            input[i] ^= 1 << rng.below(8);
        }
        1 if len > 0 => {
            let i = rng.below(len);
            input[i] = BYTES[rng.below(BYTES.len())];
        }
        2 if len > 0 => {
            let i = rng.below(len);
            let n = (1 + rng.below(16)).min(len - i);
            input.drain(i..i + n);
        }
        3 if len > 0 => {
            let i = rng.below(len);
            let n = (1 + rng.below(64)).min(len - i);
            let copy = input[i..i + n].to_vec();
            let j = at(rng);
            input.splice(j..j, copy);
        }
        4 => {
            let t = TOKENS[rng.below(TOKENS.len())].as_bytes().to_vec();
            let j = at(rng);
            input.splice(j..j, t);
        }
        5 if len > 0 => input.truncate(rng.below(len)),
        6 => {
            // a number replaced by another token
            let digits: Vec<usize> = (0..len).filter(|&i| input[i].is_ascii_digit()).collect();
            if let Some(&i) = digits.get(rng.below(digits.len().max(1))) {
                let mut j = i;
                while j < len && (input[j].is_ascii_digit() || input[j] == b'.') {
                    j += 1;
                }
                let t = TOKENS[rng.below(TOKENS.len())].as_bytes().to_vec();
                input.splice(i..j, t);
            }
        }
        7 if !pool.is_empty() => {
            let other = &pool[rng.below(pool.len())];
            if !other.is_empty() {
                let i = rng.below(other.len());
                let n = (1 + rng.below(256)).min(other.len() - i);
                let j = at(rng);
                input.splice(j..j, other[i..i + n].iter().copied());
            }
        }
        8 if len > 1 => {
            // two lines swapped
            let lines: Vec<usize> = (0..len).filter(|&i| input[i] == b'\n').collect();
            if lines.len() >= 3 {
                let a = rng.below(lines.len() - 2);
                let (s, m, e) = (lines[a] + 1, lines[a + 1] + 1, lines[a + 2] + 1);
                let mut swapped = input[m..e].to_vec();
                swapped.extend_from_slice(&input[s..m]);
                input.splice(s..e, swapped);
            }
        }
        _ => input.push(BYTES[rng.below(BYTES.len())]),
    }
}

/// The input of case `k` of a campaign seeded with `seed`: a seed as it is (the first
/// cases), mutated 1–6 times, or (one case in 32) random bytes.
pub fn case_input(target: &Target, seed: u64, k: u64) -> Vec<u8> {
    let mut rng = Rng::new(seed.wrapping_mul(0x1000_0000_01b3) ^ k);
    let seeds = &target.seeds;
    if (k as usize) < seeds.len() {
        return seeds[k as usize].clone();
    }
    if rng.below(32) == 0 {
        let n = rng.below(512);
        return (0..n).map(|_| rng.next_u64() as u8).collect();
    }
    let mut input = seeds[rng.below(seeds.len())].clone();
    for _ in 0..1 + rng.below(6) {
        mutate(&mut rng, &mut input, seeds);
    }
    input
}

/// The watchdog's view of the case in flight: its start (ms since the campaign began,
/// `u64::MAX` between cases) and input.
struct InFlight {
    started_ms: AtomicU64,
    input: Mutex<(String, Vec<u8>)>,
}

/// Runs `cases` cases of `target` (seeded) and reports. Panics are caught; a case running
/// past [`CASE_LIMIT`] aborts the process after writing its input to the temp folder.
pub fn campaign(target: &Target, cases: u64, seed: u64) -> Report {
    let scratch = tempfile::tempdir().expect("a scratch folder for the fuzz cases");
    let begun = Instant::now();
    let flight = Arc::new(InFlight { started_ms: AtomicU64::new(u64::MAX), input: Mutex::new(Default::default()) });
    let done = Arc::new(AtomicU64::new(0));
    let watchdog = {
        let (flight, done) = (Arc::clone(&flight), Arc::clone(&done));
        std::thread::spawn(move || {
            while done.load(Ordering::Relaxed) == 0 {
                std::thread::sleep(Duration::from_millis(200));
                let started = flight.started_ms.load(Ordering::Relaxed);
                let now = begun.elapsed().as_millis() as u64;
                if started != u64::MAX && now.saturating_sub(started) > CASE_LIMIT.as_millis() as u64 {
                    let (name, input) = flight.input.lock().map(|g| g.clone()).unwrap_or_default();
                    let path = std::env::temp_dir().join(format!("fuzz-hang-{name}.bin"));
                    let _ = std::fs::write(&path, &input);
                    eprintln!(
                        "fuzz: target {name}: a case ran over {CASE_LIMIT:?} (a hang); input in {}",
                        path.display()
                    );
                    std::process::abort();
                }
            }
        })
    };
    let mut report = Report::default();
    let previous_hook = std::panic::take_hook();
    let last_panic: Arc<Mutex<String>> = Arc::default();
    {
        let last_panic = Arc::clone(&last_panic);
        std::panic::set_hook(Box::new(move |info| {
            if let Ok(mut m) = last_panic.lock() {
                *m = info.to_string();
            }
        }));
    }
    for k in 0..cases {
        let input = case_input(target, seed, k);
        let dir = scratch.path().join(format!("{}-{}", target.name, k % 4));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch folder");
        if let Ok(mut g) = flight.input.lock() {
            *g = (target.name.to_owned(), input.clone());
        }
        let t = Instant::now();
        flight.started_ms.store(begun.elapsed().as_millis() as u64, Ordering::Relaxed);
        let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| (target.run)(&dir, &input)));
        flight.started_ms.store(u64::MAX, Ordering::Relaxed);
        report.slowest = report.slowest.max(t.elapsed());
        report.cases += 1;
        match outcome {
            Ok(Outcome::Parsed) => report.parsed += 1,
            Ok(Outcome::Refused(m)) if m.contains(target.must_name) => report.refused += 1,
            Ok(Outcome::Refused(m)) => {
                report.refused += 1;
                report.failures.push((input, format!("the error does not name {}: {m}", target.must_name)));
            }
            Err(_) => {
                let m = last_panic.lock().map(|m| m.clone()).unwrap_or_default();
                report.failures.push((input, format!("panicked: {m}")));
            }
        }
    }
    std::panic::set_hook(previous_hook);
    done.store(1, Ordering::Relaxed);
    let _ = watchdog.join();
    report
}

/// Caps this process's address space at `bytes` (Linux), so a parser that allocates from
/// a length field fails the run at once.
pub fn cap_address_space(bytes: u64) {
    #[cfg(target_os = "linux")]
    {
        use rustix::process::{getrlimit, setrlimit, Resource, Rlimit};
        let current = getrlimit(Resource::As);
        let cap = current.maximum.map_or(bytes, |m| m.min(bytes));
        if let Err(e) = setrlimit(Resource::As, Rlimit { current: Some(cap), maximum: current.maximum }) {
            eprintln!("fuzz: cannot cap the address space ({e}); unbounded allocations are not caught");
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = bytes;
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).expect("scratch file");
    path
}

fn outcome<T, E: std::fmt::Display>(r: Result<T, E>) -> Outcome {
    match r {
        Ok(_) => Outcome::Parsed,
        Err(e) => Outcome::Refused(format!("{e:#}")),
    }
}

fn anyhow_outcome<T>(r: anyhow::Result<T>) -> Outcome {
    match r {
        Ok(_) => Outcome::Parsed,
        Err(e) => Outcome::Refused(format!("{e:#}")),
    }
}

/// A tiny dataset written by the simulator's own writer: (sidecar, CSV) bytes.
fn tiny_dataset() -> (Vec<u8>, Vec<u8>) {
    use sim_server::generate::{generate, GenerateRequest};
    let catalog = sim_server::Catalog::embedded();
    let dir = tempfile::tempdir().expect("tmp");
    let mut config = sim_server::SimConfig::default();
    config.episode.days = 1;
    let request = GenerateRequest {
        patients: catalog.select("adult#003").expect("patient"),
        copies: 1,
        samples: 12,
        seed: 3,
        out_dir: dir.path().to_path_buf(),
        overwrite: false,
        config,
    };
    generate(&catalog, &request, &|_| {}).expect("generate a seed dataset");
    let read = |n: &str| std::fs::read(dir.path().join(n)).expect("seed file");
    // without its digest (as a recorder's sidecar), so mutated rows reach the row checks
    let mut sidecar: serde_json::Value = serde_json::from_slice(&read("dataset.json")).expect("sidecar");
    for p in sidecar["patients"].as_array_mut().expect("patients") {
        p.as_object_mut().expect("entry").remove("digest");
    }
    (serde_json::to_vec_pretty(&sidecar).expect("json"), read("adult_003.csv"))
}

/// A checkpoint for adult#003 whose every weight, bias and normalisation mean is `value`
/// (layer widths `widths`, input first, output 1) and whose λ is `lambda`.
pub fn uniform_checkpoint(widths: &[usize], value: f32, lambda: f64) -> controller::checkpoint::Checkpoint {
    use controller::checkpoint::*;
    let n = sim_server::controller::N_FEATURES;
    let layers = widths
        .windows(2)
        .map(|w| Dense { inputs: w[0], outputs: w[1], weight: vec![value; w[0] * w[1]], bias: vec![value; w[1]] })
        .collect();
    Checkpoint {
        meta: CheckpointMeta {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            state_layout: STATE_LAYOUT.into(),
            n_features: n,
            patient: "adult#003".into(),
            kind: "prior".into(),
            lambda,
            normalization: StateNormalization { mean: vec![value; n], std: vec![1.0; n] },
            action: ActionRange { min_u_per_min: 0.0, max_u_per_min: 0.05 },
            actor_layers: vec![],
            critic_layers: vec![],
            created_by: "benches".into(),
            training: serde_json::json!({}),
            files: Default::default(),
            slider: None,
        },
        actor: ActorNet { layers },
        prior: None,
    }
}

/// A small checkpoint written by the controller's own writer: (checkpoint.json with
/// digests, checkpoint.json without them, actor.bin).
fn tiny_checkpoint() -> (Vec<u8>, Vec<u8>, Vec<u8>) {
    use controller::checkpoint::*;
    let checkpoint = uniform_checkpoint(&[sim_server::controller::N_FEATURES, 3, 1], 0.01, 2.5);
    let dir = tempfile::tempdir().expect("tmp");
    checkpoint.save(dir.path()).expect("save the seed checkpoint");
    let json = std::fs::read(dir.path().join(META_FILE)).expect("json");
    let mut plain: serde_json::Value = serde_json::from_slice(&json).expect("json");
    plain.as_object_mut().expect("object").remove("files");
    let plain = serde_json::to_vec_pretty(&plain).expect("json");
    (json, plain, std::fs::read(dir.path().join(ACTOR_FILE)).expect("actor"))
}

fn fixture(name: &str) -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../trainer/tests/fixtures/nightscout").join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("fixture {}: {e}", path.display()))
}

/// A byte slice read as a request stream (no timeouts needed: it never stalls).
struct Bytes<'a>(&'a [u8]);

impl std::io::Read for Bytes<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        std::io::Read::read(&mut self.0, buf)
    }
}

impl trainer::sketch::http::Timed for Bytes<'_> {
    fn set_timeout(&mut self, _: Duration) -> std::io::Result<()> {
        Ok(())
    }
}

/// Little-endian fields read from the front of a byte slice, zero past its end.
struct Le<'a>(&'a [u8]);

impl Le<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = N.min(self.0.len());
        out[..n].copy_from_slice(&self.0[..n]);
        self.0 = &self.0[n..];
        out
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    fn features(&mut self) -> [f64; ipc_types::N_FEATURES] {
        std::array::from_fn(|_| self.f64())
    }
}

/// Bytes of an IPC batch as the fuzz target reads them: the 24-byte header, a byte naming
/// the record type (0 observation, 1 dose, 2 transition), a byte giving the receiver's
/// cohort size, then the records in their `#[repr(C)]` field order.
fn ipc_batch_bytes(header: &ipc_types::BatchHeader, record_type: u8, receiver: u8, slots: &[u32]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend(header.version.to_le_bytes());
    b.extend(header.kind.to_le_bytes());
    b.extend(header.tick.to_le_bytes());
    b.extend(header.cohort_size.to_le_bytes());
    b.extend(header.reserved.to_le_bytes());
    b.extend([record_type, receiver]);
    let size = [
        std::mem::size_of::<ipc_types::ObservationRecord>(),
        std::mem::size_of::<ipc_types::DoseRecord>(),
        std::mem::size_of::<ipc_types::TransitionRecord>(),
    ][usize::from(record_type)];
    for &slot in slots {
        let start = b.len();
        b.extend(slot.to_le_bytes());
        b.resize(start + size, 0);
        b[start + size - 8..].copy_from_slice(&0.01f64.to_le_bytes()); // a dose, a BG: any value
    }
    b
}

/// Runs the receivers' batch check on bytes laid out as [`ipc_batch_bytes`] writes them;
/// a batch that passes must hold one record per slot of the receiver's cohort, in order.
fn check_ipc_batch(input: &[u8]) -> Outcome {
    use ipc_types::*;
    let mut le = Le(input);
    let header =
        BatchHeader { version: le.u32(), kind: le.u32(), tick: le.u64(), cohort_size: le.u32(), reserved: le.u32() };
    let [record_type, receiver] = le.take::<2>();
    let n = usize::from(receiver % 16);
    fn judged<R: Slotted>(header: &BatchHeader, rows: &[R], n: usize) -> Outcome {
        match check_batch(header, rows, n) {
            Ok(Batch::Data { tick }) => {
                assert_eq!(tick, header.tick);
                assert_eq!(rows.len(), n, "a passed data batch must hold the receiver's cohort");
                assert!(rows.iter().enumerate().all(|(i, r)| r.slot() as usize == i), "slots out of order passed");
                Outcome::Parsed
            }
            Ok(Batch::EndOfRun { .. }) => Outcome::Parsed,
            Err(e) => Outcome::Refused(e.to_string()),
        }
    }
    let mut rows = Vec::new();
    match record_type % 3 {
        0 => {
            while !le.0.is_empty() {
                rows.push(ObservationRecord {
                    slot: le.u32(),
                    flags: le.u32(),
                    episode: le.u32(),
                    step: le.u32(),
                    minute: le.u64(),
                    cgm_mg_dl: le.f64(),
                    state: le.features(),
                });
            }
            judged(&header, &rows, n)
        }
        1 => {
            let mut doses = Vec::new();
            while !le.0.is_empty() {
                doses.push(DoseRecord { slot: le.u32(), reserved: le.u32(), basal_u_per_min: le.f64() });
            }
            judged(&header, &doses, n)
        }
        _ => {
            let mut transitions = Vec::new();
            while !le.0.is_empty() {
                transitions.push(TransitionRecord {
                    slot: le.u32(),
                    episode: le.u32(),
                    step: le.u32(),
                    flags: le.u32(),
                    state: le.features(),
                    action_u_per_min: le.f64(),
                    reward: le.f64(),
                    next_state: le.features(),
                    bg_mg_dl: le.f64(),
                    cgm_mg_dl: le.f64(),
                    carbs_g: le.f64(),
                    insulin_u: le.f64(),
                    bolus_u: le.f64(),
                });
            }
            judged(&header, &transitions, n)
        }
    }
}

/// Every target.
pub fn targets() -> Vec<Target> {
    let (sidecar, csv) = tiny_dataset();
    let (ckpt_json, ckpt_plain, actor) = tiny_checkpoint();
    let labels_rows = b"patient,episode,step,reward\nadult#003,0,0,0.5\nadult#003,0,1,-1\nadult#003,1,0,0\n".to_vec();
    let labels_time =
        b"patient,episode,step,time,reward\nme,0,0,2024-03-01T10:00:00Z,0.5\nme,0,1,2024-03-01T10:03:00Z,0.75\n"
            .to_vec();
    let replay = b"minute,CHO_input_g,insulin_U_per_min\n0,0,0.01\n1,45,0.01\n2,0,0.02\n3,0,0\n".to_vec();
    let serve_toml = sim_server::run_config::ServeConfig::default().to_toml().into_bytes();
    let sim_toml = sim_server::SimConfig::default().to_toml().into_bytes();
    let train_toml = toml::to_string(&trainer::learn::config::TrainConfig::default()).expect("toml").into_bytes();
    let sweeps: Vec<Vec<u8>> = ["bg-targets.toml", "common-goals.toml", "robustness-noise.toml"]
        .iter()
        .map(|f| std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("../sweeps").join(f)).expect("sweep file"))
        .collect();
    let entries = vec![fixture("entries-mgdl.json"), fixture("entries-mmol.json"), fixture("entries-malformed.json")];
    let treatments = vec![fixture("treatments.json")];
    let entries_ok = entries[0].clone();
    let profile_json = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../trainer/tests/fixtures/nightscout-profile/profile.json"),
    )
    .expect("profile fixture");
    let http = vec![
        b"GET /api/labels HTTP/1.1\r\nHost: 127.0.0.1:8787\r\nX-Paint-Token: ab\r\n\r\n".to_vec(),
        b"POST /api/labels HTTP/1.1\r\nHost: localhost:1\r\nContent-Type: application/json\r\nContent-Length: 30\r\n\r\n{\"start\": 0, \"values\": [0.5]}\n".to_vec(),
    ];
    let batch = |kind: ipc_types::BatchKind, cohort: u32| ipc_types::BatchHeader {
        version: ipc_types::MESSAGE_VERSION,
        kind: kind as u32,
        tick: 41,
        cohort_size: cohort,
        reserved: 0,
    };
    let ipc = vec![
        ipc_batch_bytes(&batch(ipc_types::BatchKind::Data, 2), 0, 2, &[0, 1]),
        ipc_batch_bytes(&batch(ipc_types::BatchKind::Data, 3), 1, 3, &[0, 1, 2]),
        ipc_batch_bytes(&batch(ipc_types::BatchKind::Data, 1), 2, 1, &[0]),
        ipc_batch_bytes(&batch(ipc_types::BatchKind::EndOfRun, 3), 1, 3, &[]),
    ];
    let (sidecar_for_csv, csv_for_sidecar) = (sidecar.clone(), csv.clone());
    let (actor_for_json, json_for_actor) = (actor.clone(), ckpt_json.clone());
    vec![
        Target {
            name: "dataset_csv",
            seeds: vec![csv],
            must_name: "adult_003.csv",
            run: Box::new(move |dir, input| {
                write(dir, "dataset.json", &sidecar_for_csv);
                write(dir, "adult_003.csv", input);
                outcome(trainer::data::load_patient(dir, "adult#003"))
            }),
        },
        Target {
            name: "dataset_sidecar",
            seeds: vec![sidecar],
            must_name: "dataset.json",
            run: Box::new(move |dir, input| {
                write(dir, "dataset.json", input);
                write(dir, "adult_003.csv", &csv_for_sidecar);
                match trainer::data::load_patient(dir, "adult#003") {
                    // a sidecar edit that points at another file or patient is named by that file
                    Err(e @ trainer::data::DatasetError::UnknownPatient { .. }) => {
                        Outcome::Refused(format!("dataset.json: {e}"))
                    }
                    r => outcome(r),
                }
            }),
        },
        Target {
            name: "labels",
            seeds: vec![labels_rows, labels_time],
            must_name: "labels.csv",
            run: Box::new(|dir, input| outcome(trainer::labels::read_labels(&write(dir, "labels.csv", input), false))),
        },
        Target {
            name: "nightscout_entries",
            seeds: entries,
            must_name: "entries.json",
            run: Box::new(|dir, input| {
                let path = write(dir, "entries.json", input);
                anyhow_outcome(trainer::data::nightscout::import(&path, None, trainer::data::nightscout::Units::Auto))
            }),
        },
        Target {
            name: "nightscout_treatments",
            seeds: treatments,
            must_name: "treatments.json",
            run: Box::new(move |dir, input| {
                let e = write(dir, "entries.json", &entries_ok);
                let t = write(dir, "treatments.json", input);
                anyhow_outcome(trainer::data::nightscout::import(&e, Some(&t), trainer::data::nightscout::Units::Auto))
            }),
        },
        Target {
            name: "nightscout_profile",
            seeds: vec![profile_json],
            must_name: "profile.json",
            run: Box::new(move |_dir, input| {
                let text = String::from_utf8_lossy(input);
                // the parsed profile must answer for any time of the records
                anyhow_outcome(trainer::data::profile::Profiles::parse(&text, "profile.json", &[]).and_then(|p| {
                    for k in 0..48 {
                        p.scheduled_basal_u_per_h(1_710_043_200_000 + k * 1_800_000)?;
                    }
                    Ok(p)
                }))
            }),
        },
        Target {
            name: "replay_inputs",
            seeds: vec![replay],
            must_name: "inputs.csv",
            run: Box::new(|dir, input| outcome(sim_server::replay::read_inputs(&write(dir, "inputs.csv", input)))),
        },
        Target {
            name: "run_config",
            seeds: vec![serve_toml],
            must_name: "run.toml",
            run: Box::new(|dir, input| {
                outcome(sim_server::run_config::ServeConfig::load(&write(dir, "run.toml", input)))
            }),
        },
        Target {
            name: "sim_config",
            seeds: vec![sim_toml],
            must_name: "sim.toml",
            run: Box::new(|dir, input| outcome(sim_server::SimConfig::load(&write(dir, "sim.toml", input)))),
        },
        Target {
            name: "train_config",
            seeds: vec![train_toml],
            must_name: "train.toml",
            run: Box::new(|dir, input| {
                let path = write(dir, "train.toml", input);
                anyhow_outcome(trainer::learn::config::TrainConfig::resolve(
                    trainer::learn::config::Profile::Quick,
                    Some(&path),
                ))
            }),
        },
        Target {
            name: "sweep_file",
            seeds: sweeps,
            must_name: "sweep.toml",
            run: Box::new(|dir, input| outcome(trainer::sweep::SweepFile::load(&write(dir, "sweep.toml", input)))),
        },
        Target {
            name: "checkpoint_json",
            seeds: vec![ckpt_json, ckpt_plain],
            must_name: "checkpoint",
            run: Box::new(move |dir, input| {
                write(dir, "checkpoint.json", input);
                write(dir, "actor.bin", &actor_for_json);
                outcome(controller::checkpoint::Checkpoint::load(dir))
            }),
        },
        Target {
            name: "checkpoint_weights",
            seeds: vec![actor],
            must_name: "actor.bin",
            run: Box::new(move |dir, input| {
                write(dir, "checkpoint.json", &json_for_actor);
                write(dir, "actor.bin", input);
                outcome(controller::checkpoint::Checkpoint::load(dir))
            }),
        },
        Target {
            name: "sketch_http",
            seeds: http,
            must_name: "",
            run: Box::new(|_, input| {
                let r = trainer::sketch::http::read_request(&mut Bytes(input), 1 << 20, Duration::from_secs(5));
                outcome(r)
            }),
        },
        Target { name: "ipc_batch", seeds: ipc, must_name: "", run: Box::new(|_, input| check_ipc_batch(input)) },
    ]
}
