//! The dataset built from Nightscout records is the simulator's own state: a simulated
//! dataset exported by `sim-server export-nightscout` (3-minute entries, unrounded) and
//! built again by `trainer dataset` gives the same transitions, features to 1e-9; exported
//! as a real upload looks (5-minute entries, Nightscout's rounding) the difference is
//! measured and printed.

use std::collections::BTreeMap;
use std::path::Path;

use sim_server::generate::{generate, GenerateRequest};
use sim_server::nightscout_export::{export, ExportOptions};
use sim_server::{Catalog, SimConfig};
use trainer::data::nightscout::{import_in, Units};
use trainer::data::own_records::{build_dataset, BuildOptions};
use trainer::data::profile::Profiles;

/// Every column of a dataset CSV as text, by name.
fn columns(path: &Path) -> BTreeMap<String, Vec<String>> {
    let mut rdr = csv::Reader::from_path(path).expect("csv");
    let names: Vec<String> = rdr.headers().expect("header").iter().map(str::to_owned).collect();
    let mut out: BTreeMap<String, Vec<String>> = names.iter().map(|n| (n.clone(), Vec::new())).collect();
    for rec in rdr.records() {
        let rec = rec.expect("row");
        for (n, v) in names.iter().zip(rec.iter()) {
            out.get_mut(n).expect("column").push(v.to_owned());
        }
    }
    out
}

fn numbers(c: &BTreeMap<String, Vec<String>>, name: &str) -> Vec<f64> {
    c[name].iter().map(|v| v.parse().unwrap_or_else(|_| panic!("{name}: {v}"))).collect()
}

/// Builds the dataset of the export in `ns` into `out`.
fn build(ns: &Path, out: &Path, weight_kg: f64) -> trainer::data::own_records::BuildSummary {
    let text = std::fs::read_to_string(ns.join("profile.json")).expect("profile");
    let tz = Profiles::parse(&text, "profile.json", &[]).expect("profile").records[0].store[0].tz().clone();
    let import =
        import_in(&ns.join("entries.json"), Some(&ns.join("treatments.json")), Units::MgDl, &tz).expect("import");
    let profiles = Profiles::parse(&text, "profile.json", &import.switches).expect("profile");
    let opts = BuildOptions {
        patient: "adult#003".into(),
        weight_kg,
        max_basal_u_per_h: None,
        min_episode_steps: 1,
        sources: vec![],
    };
    build_dataset(&import, &profiles, &opts, out).expect("build")
}

#[test]
fn a_simulated_patient_exported_to_nightscout_and_built_again_has_the_simulators_state() {
    let tmp = tempfile::tempdir().expect("tmp");
    let catalog = Catalog::embedded();
    let mut config = SimConfig::default();
    config.episode.days = 1; // three episodes (the last one cut short) in 1,200 steps
    let data = tmp.path().join("sim");
    let request = GenerateRequest {
        patients: vec![catalog.patient("adult#003").expect("patient")],
        copies: 1,
        samples: 1_200,
        seed: 3,
        out_dir: data.clone(),
        overwrite: false,
        config,
    };
    let sidecar = generate(&catalog, &request, &|_| {}).expect("generate");
    let weight = sidecar.patients[0].body_weight_kg;
    let ns = tmp.path().join("ns");
    let summary = export(&data, None, &ns, &ExportOptions::default()).expect("export");
    assert_eq!(summary.episodes, 3);
    let built = build(&ns, &tmp.path().join("built"), weight);
    assert_eq!((built.rows, built.episodes, built.gaps.len()), (1_200, 3, 2));
    let sim = columns(&data.join("adult_003.csv"));
    let real = columns(&built.file);
    assert_eq!(sim["episode"], real["episode"]);
    assert_eq!(sim["step"], real["step"]);
    let features = sim_server::features::feature_names();
    let mut worst = (0.0f64, String::new());
    for f in features.iter().flat_map(|f| [format!("s_{f}"), format!("next_{f}")]) {
        for (i, (a, b)) in numbers(&sim, &f).iter().zip(numbers(&real, &f)).enumerate() {
            let d = (a - b).abs();
            assert!(d <= 1e-9, "{f}, row {i}: simulator {a}, built from the export {b}");
            if d > worst.0 {
                worst = (d, f.clone());
            }
        }
    }
    for c in ["reward", "cgm_mg_dl", "carbs_g", "insulin_u", "bolus_u"] {
        for (i, (a, b)) in numbers(&sim, c).iter().zip(numbers(&real, c)).enumerate() {
            assert!((a - b).abs() <= 1e-9, "{c}, row {i}: simulator {a}, built {b}");
        }
    }
    // the action is the basal the pump delivered (after its quantisation), not the request
    let delivered: Vec<f64> =
        numbers(&sim, "insulin_u").iter().zip(numbers(&sim, "bolus_u")).map(|(i, b)| (i - b) / 3.0).collect();
    for (a, b) in delivered.iter().zip(numbers(&real, "action_u_per_min")) {
        assert!((a - b).abs() <= 1e-12, "{a} {b}");
    }
    assert!(real["bg_mg_dl"].iter().all(|v| v == "NaN"), "no true BG in real records");
    assert!(real["terminated"].iter().all(|v| v == "0"));
    println!("3-minute unrounded round trip: largest feature difference {:.2e} ({})", worst.0, worst.1);
    // the trainer reads it like any dataset
    let t = trainer::data::load_patient(&tmp.path().join("built"), "adult#003").expect("load");
    assert_eq!(t.len(), 1_200);

    // what a real upload looks like: 5-minute entries, Nightscout's rounding
    let ns5 = tmp.path().join("ns5");
    export(&data, None, &ns5, &ExportOptions { every_minutes: 5, round: true, ..ExportOptions::default() })
        .expect("export");
    let built5 = build(&ns5, &tmp.path().join("built5"), weight);
    let real5 = columns(&built5.file);
    assert_eq!(built5.episodes, 3);
    println!("5-minute rounded export: {} transitions (simulator: {})", built5.rows, sim["step"].len());
    let mut report = Vec::new();
    for f in ["s_cgm_mg_dl", "s_cgm_mean_0_30min_mg_dl", "s_insulin_mean_0_30min_u_per_min", "s_iob_u", "s_cob_g"] {
        let (a, b) = (numbers(&sim, f), numbers(&real5, f));
        let n = a.len().min(b.len());
        let diffs: Vec<f64> = (0..n).map(|i| (a[i] - b[i]).abs()).collect();
        let mean = diffs.iter().sum::<f64>() / n as f64;
        let max = diffs.iter().copied().fold(0.0, f64::max);
        report.push((f, mean, max));
        println!("5-minute rounded export: {f}: mean |difference| {mean:.4}, largest {max:.4}");
    }
    // a reading is at most half a mg/dL off from rounding plus the 5-minute interpolation
    assert!(report[0].1 < 2.0, "{report:?}");
}

#[test]
fn the_export_refuses_what_it_cannot_write() {
    let tmp = tempfile::tempdir().expect("tmp");
    let e = export(
        tmp.path(),
        None,
        &tmp.path().join("o"),
        &ExportOptions { every_minutes: 4, ..ExportOptions::default() },
    )
    .expect_err("4 minutes");
    assert!(e.to_string().contains("every 3 minutes") && e.to_string().contains("5"), "{e}");
    let e = export(tmp.path(), None, &tmp.path().join("o"), &ExportOptions::default()).expect_err("no dataset");
    assert!(e.to_string().contains("dataset.json"), "{e}");
}
