//! Fidelity contract (SPEC §1): replaying simglucose's own input scripts reproduces its
//! trajectories to |ΔGsub| ≤ 1e-6 mg/dL at every minute and every state to ≤ 1e-6 × its
//! maximum over the day. Files in `tests/golden/` are copies of
//! `shared/reference/simglucose/trajectories/` plus extra scripts made the same way
//! (see `tests/golden/README.md`).

use std::path::{Path, PathBuf};

use sim_server::params::N_STATES;
use sim_server::patient::STATE_NAMES;
use sim_server::replay::{read_inputs, replay};
use sim_server::{Catalog, Integrator};

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

/// Reads the expected states and Gsub of a reference file.
fn expected(path: &Path) -> (Vec<[f64; N_STATES]>, Vec<f64>) {
    let mut rdr = csv::Reader::from_path(path).expect("reference file");
    let headers = rdr.headers().expect("header").clone();
    let idx = |name: &str| headers.iter().position(|h| h == name).unwrap_or_else(|| panic!("{name}"));
    let cols: Vec<usize> = STATE_NAMES.iter().map(|n| idx(n)).collect();
    let gsub = idx("Gsub_mg_dL");
    let (mut states, mut g) = (Vec::new(), Vec::new());
    for rec in rdr.records() {
        let rec = rec.expect("row");
        let mut s = [0.0; N_STATES];
        for (i, c) in cols.iter().enumerate() {
            s[i] = rec[*c].parse().expect("number");
        }
        states.push(s);
        g.push(rec[gsub].parse().expect("number"));
    }
    (states, g)
}

fn check(file: &str, patient: &str) {
    let path = golden_dir().join(file);
    let inputs = read_inputs(&path).expect("inputs");
    let params = Catalog::embedded().patient(patient).expect("patient");
    let got = replay(params, Integrator::Exact, &inputs).expect("replay");
    let (want_states, want_gsub) = expected(&path);
    assert_eq!(got.len(), want_gsub.len());
    let mut max_state_max = [0.0f64; N_STATES];
    for s in &want_states {
        for i in 0..N_STATES {
            max_state_max[i] = max_state_max[i].max(s[i].abs());
        }
    }
    let mut worst_gsub = 0.0f64;
    for (k, r) in got.iter().enumerate() {
        let dg = (r.gsub_mg_dl - want_gsub[k]).abs();
        worst_gsub = worst_gsub.max(dg);
        assert!(dg <= 1e-6, "{file} minute {k}: Gsub {} vs {}", r.gsub_mg_dl, want_gsub[k]);
        for i in 0..N_STATES {
            let tol = 1e-6 * max_state_max[i].max(f64::MIN_POSITIVE);
            let d = (r.state[i] - want_states[k][i]).abs();
            assert!(d <= tol, "{file} minute {k} {}: {} vs {}", STATE_NAMES[i], r.state[i], want_states[k][i]);
        }
    }
    eprintln!("{file}: max |dGsub| = {worst_gsub:e} mg/dL");
}

#[test]
fn adolescent_006_day_a() {
    check("adolescent_006_dayA.csv", "adolescent#006");
}

#[test]
fn adult_003_day_a() {
    check("adult_003_dayA.csv", "adult#003");
}

#[test]
fn child_004_day_a() {
    check("child_004_dayA.csv", "child#004");
}

/// Other patients and scripts, made by `benches/scripts/make_golden.py` with simglucose
/// itself: whole meals announced at once, meals extended while eating, a pump suspension,
/// a temp basal, a correction bolus, and (child#009) a fall to Gsub ≈ 0 that exercises
/// the derivative clamps.
#[test]
fn extra_patients_and_scripts() {
    for (file, patient) in [
        ("extra_adolescent_001_seed1.csv", "adolescent#001"),
        ("extra_adolescent_009_seed2.csv", "adolescent#009"),
        ("extra_adult_007_seed3.csv", "adult#007"),
        ("extra_adult_010_seed4.csv", "adult#010"),
        ("extra_child_001_seed5.csv", "child#001"),
        ("extra_child_009_seed6.csv", "child#009"),
    ] {
        check(file, patient);
    }
}
