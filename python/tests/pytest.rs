//! Runs the Python package's pytest suite (`python/tests/test_envs.py`) as part of `cargo
//! test --workspace`: a virtualenv under the target directory with pinned gymnasium, numpy,
//! pytest and maturin, the package built into it by `maturin develop --release` (into a
//! target directory of its own: the outer `cargo test` holds the workspace's), then pytest.
//!
//! Without Python, pip's registry or a venv module the test says SKIPPED, unless
//! `PAINT_PYTHON_TESTS=require` (as `.ci/run` sets), where that is a failure.
//!
//! The checkpoint tests (`test_checkpoints.py`) read checkpoints written here by the
//! controller's own `Checkpoint::save_with` (a π_priori with critics and a slider on it,
//! seeded weights, the state normalisation fitted on a generated dataset's states): what
//! they check is the format (safetensors in torch's layout) and the actor's doses, which
//! do not depend on how the weights were learnt.

use std::path::{Path, PathBuf};
use std::process::Command;

use controller::checkpoint::{layer_bytes, ActionRange, ActorNet, Checkpoint, CheckpointMeta, Dense, CRITIC_FILE};
use controller::slider::SliderSpec;
use rand::{Rng, SeedableRng};
use sim_server::controller::N_FEATURES;

/// The test tools, pinned; Minari 0.5.4's HDF5 storage imports pillow without declaring it.
const PINNED: [&str; 7] = [
    "maturin==1.7.4",
    "gymnasium==1.2.2",
    "numpy==2.2.6",
    "pytest==8.3.5",
    "safetensors==0.7.0",
    "minari[hdf5]==0.5.4",
    "pillow==11.3.0",
];

fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../target"))
}

fn run(what: &str, c: &mut Command) -> Result<String, String> {
    let o = c.output().map_err(|e| format!("{what}: cannot start: {e}"))?;
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    if o.status.success() {
        Ok(text)
    } else {
        Err(format!("{what} failed ({}):\n{text}", o.status))
    }
}

/// torch for the actor's rebuild in `test_checkpoints.py`, installed only when
/// `PAINT_TORCH_TESTS=require` (as `.ci/run` sets): PyPI's Linux wheel pulls about 4.5 GB of
/// CUDA libraries, too much to ask of every newcomer's first test run.
const TORCH: &str = "torch==2.16.0";

fn torch_required() -> bool {
    std::env::var("PAINT_TORCH_TESTS").is_ok_and(|v| v == "require")
}

/// The virtualenv with the pinned tools (and torch where required), made once per target
/// directory.
fn venv() -> Result<PathBuf, String> {
    let dir = target_dir().join("paint-py-venv");
    let python = dir.join("bin/python");
    let stamp = dir.join("pinned.txt");
    if std::fs::read_to_string(&stamp).ok().as_deref() != Some(PINNED.join("\n").as_str()) {
        run("python3 -m venv", Command::new("python3").args(["-m", "venv", "--clear"]).arg(&dir))?;
        run("pip install", Command::new(&python).args(["-m", "pip", "install", "-q"]).args(PINNED))?;
        std::fs::write(&stamp, PINNED.join("\n")).map_err(|e| format!("{}: {e}", stamp.display()))?;
    }
    let torch_stamp = dir.join("torch.txt");
    if torch_required() && std::fs::read_to_string(&torch_stamp).ok().as_deref() != Some(TORCH) {
        run("pip install torch", Command::new(&python).args(["-m", "pip", "install", "-q", TORCH]))?;
        std::fs::write(&torch_stamp, TORCH).map_err(|e| format!("{}: {e}", torch_stamp.display()))?;
    }
    Ok(python)
}

/// Layers `sizes[0] → … → sizes[last]` with seeded weights of He scale (so the ReLUs and the
/// tanh are neither dead nor saturated on normalised inputs).
fn seeded_layers(sizes: &[usize], seed: u64) -> Vec<Dense> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    sizes
        .windows(2)
        .map(|w| {
            let scale = (6.0 / w[0] as f32).sqrt();
            Dense {
                inputs: w[0],
                outputs: w[1],
                weight: (0..w[0] * w[1]).map(|_| rng.random_range(-scale..scale) * 0.5).collect(),
                bias: (0..w[1]).map(|_| rng.random_range(-0.1..0.1)).collect(),
            }
        })
        .collect()
}

/// A dataset of adult#003 (`data/`), and checkpoints on its state statistics: `prior/` (a
/// π_priori with critics) and `slider/` (a slider on it, safe to λ = 2, saved at 1.5).
fn write_fixtures(dir: &Path) -> Result<(), String> {
    let catalog = sim_server::Catalog::embedded();
    let data = dir.join("data");
    let request = sim_server::generate::GenerateRequest {
        patients: vec![catalog.patient("adult#003").map_err(|e| e.to_string())?],
        copies: 1,
        samples: 1440,
        seed: 7,
        out_dir: data.clone(),
        overwrite: true,
        config: sim_server::SimConfig::preset("paper").map_err(|e| e.to_string())?,
    };
    let sidecar = sim_server::generate::generate(&catalog, &request, &|_| {}).map_err(|e| e.to_string())?;
    let mut reader = csv::Reader::from_path(data.join(&sidecar.patients[0].file)).map_err(|e| e.to_string())?;
    let header = reader.headers().map_err(|e| e.to_string())?.clone();
    let columns: Vec<usize> = sim_server::features::feature_names()
        .iter()
        .map(|n| header.iter().position(|h| h == format!("s_{n}")).ok_or(format!("no column s_{n}")))
        .collect::<Result<_, _>>()?;
    let mut sums = [(0.0f64, 0.0f64); N_FEATURES];
    let mut rows = 0.0;
    for record in reader.records() {
        let record = record.map_err(|e| e.to_string())?;
        for (s, &c) in sums.iter_mut().zip(&columns) {
            let v: f64 = record[c].parse().map_err(|e| format!("{e}"))?;
            *s = (s.0 + v, s.1 + v * v);
        }
        rows += 1.0;
    }
    let mean: Vec<f32> = sums.iter().map(|s| (s.0 / rows) as f32).collect();
    let std: Vec<f32> = sums.iter().map(|s| (s.1 / rows - (s.0 / rows).powi(2)).max(0.0).sqrt() as f32).collect();
    let action = ActionRange {
        min_u_per_min: 0.0,
        max_u_per_min: 9.0 * catalog.patient("adult#003").map_err(|e| e.to_string())?.basal_u_per_min(),
    };
    let prior = seeded_layers(&[N_FEATURES, 64, 64, 1], 1);
    let critic = |seed| seeded_layers(&[N_FEATURES + 1, 64, 64, 1], seed);
    let meta = CheckpointMeta {
        format: controller::checkpoint::FORMAT.into(),
        format_version: controller::checkpoint::FORMAT_VERSION,
        state_layout: controller::checkpoint::STATE_LAYOUT.into(),
        n_features: N_FEATURES,
        patient: "adult#003".into(),
        kind: "prior".into(),
        lambda: 2.5,
        normalization: controller::checkpoint::StateNormalization { mean, std },
        action,
        actor_layers: Vec::new(),
        critic_layers: critic(2).iter().map(|d| [d.inputs, d.outputs]).collect(),
        files: Default::default(),
        created_by: "python/tests/pytest.rs (seeded weights)".into(),
        training: serde_json::json!({}),
        slider: None,
    };
    let critics: Vec<Dense> = critic(2).into_iter().chain(critic(3)).collect();
    let prior_checkpoint = Checkpoint { meta: meta.clone(), actor: ActorNet { layers: prior.clone() }, prior: None };
    prior_checkpoint
        .save_with(&dir.join("prior"), &[(CRITIC_FILE, &layer_bytes(&critics))])
        .map_err(|e| e.to_string())?;
    let slider = Checkpoint {
        meta: CheckpointMeta {
            kind: "tuned".into(),
            lambda: 1.5,
            critic_layers: Vec::new(),
            slider: Some(SliderSpec {
                radius_per_lambda: 0.2,
                lambda_max: 5.0,
                low_guard_mg_dl: 112.5,
                guard: Default::default(),
                high_guard_mg_dl: None,
                safe_lambda_max: Some(2.0),
                prior_layers: prior.iter().map(|d| [d.inputs, d.outputs]).collect(),
            }),
            ..meta
        },
        actor: ActorNet { layers: seeded_layers(&[N_FEATURES + 1, 64, 64, 1], 4) },
        prior: Some(ActorNet { layers: prior }),
    };
    slider.save(&dir.join("slider")).map_err(|e| e.to_string())
}

#[test]
fn the_python_package_passes_its_pytest_suite() {
    let required = std::env::var("PAINT_PYTHON_TESTS").is_ok_and(|v| v == "require");
    let python = match venv() {
        Ok(p) => p,
        Err(e) if !required => {
            eprintln!("SKIPPED: the Python tools could not be installed ({e}); PAINT_PYTHON_TESTS=require makes this a failure");
            return;
        }
        Err(e) => panic!("{e}"),
    };
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bin = python.parent().expect("venv bin");
    run(
        "maturin develop",
        Command::new(bin.join("maturin"))
            .args(["develop", "--release", "--quiet"])
            .current_dir(crate_dir)
            .env("VIRTUAL_ENV", bin.parent().expect("venv"))
            .env("CARGO_TARGET_DIR", target_dir().join("paint-py-build")),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let fixtures = tempfile::tempdir().expect("a temporary folder");
    write_fixtures(fixtures.path()).unwrap_or_else(|e| panic!("the checkpoint fixtures: {e}"));
    let out = run(
        "pytest",
        Command::new(&python)
            .args(["-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", "tests"])
            .current_dir(crate_dir)
            .env("PAINT_TEST_FIXTURES", fixtures.path()),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    // only the torch rebuild may skip, and only where torch is not required ([`TORCH`]);
    // every other test must run
    let skipped = |l: &str| l.starts_with("SKIPPED") && (torch_required() || !l.contains("torch is not installed"));
    assert!(out.contains("passed") && !out.contains("failed") && !out.lines().any(skipped), "{out}");
    eprintln!("{}", out.lines().last().unwrap_or_default());
}
