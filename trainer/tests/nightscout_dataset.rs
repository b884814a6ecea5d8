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
    let tz = Profiles::parse(&text, "profile.json", &[]).expect("profile").default_tz().clone();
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

/// Records written for the purpose (`fixtures/nightscout-profile/`): 5-minute entries
/// exported newest first, a profile in Europe/Berlin whose basal changes at 06:00 local, a
/// percent temp basal, a pump suspend and resume, an SMB, carbs stamped in local time
/// without an offset (OpenAPS's `timestamp`), a profile switch. Built with the `trainer
/// dataset` command, each step's action is the basal the pump delivered.
#[test]
fn the_builder_reads_schedules_temps_suspends_smbs_and_switches() {
    let tmp = tempfile::tempdir().expect("tmp");
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/nightscout-profile");
    let out = tmp.path().join("me");
    // `trainer dataset` on the fixture records with `args` (then --out `to`)
    let dataset = |args: &[&str], to: &Path| {
        std::process::Command::new(env!("CARGO_BIN_EXE_trainer"))
            .args(["dataset", "--nightscout"])
            .arg(fixtures.join("entries.json"))
            .arg("--treatments")
            .arg(fixtures.join("treatments.json"))
            .arg("--profile")
            .arg(fixtures.join("profile.json"))
            .args(args)
            .arg("--out")
            .arg(to)
            .output()
            .expect("trainer dataset")
    };
    let run = || dataset(&["--weight-kg", "70", "--max-basal", "2", "--min-episode-steps", "10"], &out);
    let o = run();
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{text}");
    assert!(text.contains("80 transitions in 1 episodes"), "{text}");
    let t = trainer::data::load_patient(&out, "me").expect("load");
    let u_per_h = |k: usize| f64::from(t.action[k]) * 60.0;
    let close =
        |k: usize, want: f64| assert!((u_per_h(k) - want).abs() < 1e-5, "step {k}: {} U/h, want {want}", u_per_h(k));
    // grid step k is 04:00Z + 3k min; Berlin is UTC+1 in March
    close(0, 0.6); // 05:00 local: the night rate
    close(10, 0.3); // 04:30Z: a -50 % temp basal of 0.6
    close(19, 0.3);
    close(20, 1.0); // 05:00Z = 06:00 local: the day rate (the temp basal ended)
    close(30, 0.0); // suspended from 05:30Z
    close(39, 0.0);
    close(40, 1.0); // resumed at 06:00Z
    assert!((t.bolus_u[50] - 0.3).abs() < 1e-6, "the SMB is insulin delivered, in the bolus column");
    close(50, 1.0);
    assert_eq!(t.carbs_g[60], 20.0, "carbs stamped 08:00 local without an offset land at 07:00Z");
    close(70, 0.2); // the switch to Sport at 07:30Z
                    // insulin features see the SMB: the last 30-min mean rises by 0.3 U / 30 min
    let before = f64::from(t.state[51][9]);
    let expected_mean = (9.0 * 3.0 * (1.0 / 60.0) + (3.0 / 60.0 + 0.3)) / 30.0;
    assert!((before - expected_mean).abs() < 1e-5, "{before} vs {expected_mean}");
    // labels drawn on the imported records (the sketch page keeps their UTC time) join the
    // built dataset's rows by time; one on the last reading (no transition's state) is unused
    let label = |time: &str, reward: f32| trainer::labels::LabelRow {
        patient: "me".into(),
        episode: 0,
        step: 999,
        time: Some(time.into()),
        reward,
    };
    let labels =
        [label("2024-03-10T04:03:00Z", 0.5), label("2024-03-10T05:00:00Z", -0.5), label("2024-03-10T08:00:00Z", 1.0)];
    let file = Path::new("sketch-labels.csv");
    let (rows, values) = trainer::labels::join_to_rows(&t, &labels, file).expect("join by time");
    assert_eq!((rows, values), (vec![1, 20], vec![0.5, -0.5]));
    let mut untimed = t.clone();
    untimed.state_time_utc_ms.clear();
    let e = trainer::labels::join_to_rows(&untimed, &labels, file).expect_err("no row times").to_string();
    assert!(e.contains("trainer dataset"), "{e}");
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("dataset.json")).expect("sidecar")).expect("json");
    assert_eq!(sidecar["provenance"]["profile_timezone"], "Europe/Berlin");
    // the scheduled basal over time travels with the dataset (the offline judge's basal
    // policy): the night rate, the day rate from 06:00 local, Sport from the switch; temp
    // basals and the suspend are deliveries, not the schedule
    let data = trainer::data::load_data(&out, "me").expect("load data");
    let schedule = data.basal_schedule.expect("a records dataset has its schedule");
    let at = |k: i64| schedule.at(t.state_time_utc_ms[0] + k * 180_000) * 60.0;
    for (k, want) in [(0, 0.6), (10, 0.6), (19, 0.6), (20, 1.0), (30, 1.0), (69, 1.0), (70, 0.2), (79, 0.2)] {
        assert!((at(k) - want).abs() < 1e-9, "step {k}: scheduled {} U/h, want {want}", at(k));
    }
    assert_eq!(schedule.changes().len(), 3, "{:?}", schedule.changes());
    assert_eq!(sidecar["patients"][0]["action_max_u_per_min"].as_f64(), Some(2.0 / 60.0));
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt as _;
        let mode = |p: &Path| std::fs::metadata(p).expect("meta").permissions().mode() & 0o777;
        assert_eq!((mode(&out), mode(&out.join("me.csv")), mode(&out.join("dataset.json"))), (0o700, 0o600, 0o600));
    }
    // a name with a comma is quoted where the rows hold it, and the dataset and its labels read back
    let doe = tmp.path().join("doe");
    let o =
        dataset(&["--weight-kg", "70", "--max-basal", "2", "--min-episode-steps", "10", "--patient", "Doe, J"], &doe);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let d = trainer::data::load_patient(&doe, "Doe, J").expect("a quoted name reads back");
    assert_eq!((d.patient.as_str(), d.len()), ("Doe, J", t.len()));
    let labels_file = tmp.path().join("doe-labels.csv");
    let doe_label = trainer::labels::LabelRow { patient: "Doe, J".into(), ..label("2024-03-10T05:00:00Z", 0.5) };
    trainer::labels::write_labels(&labels_file, true, &[doe_label]).expect("write labels");
    let back = trainer::labels::read_labels(&labels_file, false).expect("read labels");
    assert_eq!(back[0].patient, "Doe, J");
    // a second run does not overwrite the person's dataset
    let o = run();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("already holds a dataset"));
    // a schedule above the maximum basal is refused before anything is written
    let low = tmp.path().join("low-max");
    let e = dataset(&["--weight-kg", "70", "--max-basal", "0.9"], &low);
    let err = String::from_utf8_lossy(&e.stderr);
    assert!(!e.status.success() && err.contains("schedules 1.000 U/h") && err.contains("--max-basal"), "{err}");
    assert!(!low.exists(), "nothing written");
    // without a maximum basal the builder says where one comes from
    let e = dataset(&["--weight-kg", "70"], &tmp.path().join("no-max"));
    let err = String::from_utf8_lossy(&e.stderr);
    assert!(!e.status.success() && err.contains("--max-basal"), "{err}");
}
