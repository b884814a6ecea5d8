//! `trainer twin` on a tiny budget: a twin identified from a simulated patient's records
//! loads as a patient and runs in closed loop; records it cannot be fitted on are refused.

use sim_server::config::ScenarioKind;
use sim_server::generate::{generate, GenerateRequest};
use sim_server::twin::TwinFile;
use sim_server::{Catalog, SimConfig};
use trainer::data::load_data;
use trainer::evaluate::{evaluate, EvalPolicy};
use trainer::twin::replay::Replay;
use trainer::twin::{identify, refuse_unfit_records, TwinRequest};

/// `days` days of adult#003 under the PID demonstrator (default config, seed 3).
fn records(dir: &std::path::Path, days: u64) {
    let catalog = Catalog::embedded();
    let request = GenerateRequest {
        patients: catalog.select("adult#003").expect("p"),
        copies: 1,
        samples: days * 480,
        seed: 3,
        out_dir: dir.to_path_buf(),
        overwrite: false,
        config: SimConfig::default(),
    };
    generate(&catalog, &request, &|_| {}).expect("generate");
}

fn small_request(data: &std::path::Path, out: &std::path::Path) -> TwinRequest {
    TwinRequest {
        members: 2,
        bases: 1,
        max_iters: 25,
        holdout_fraction: 0.25,
        exclude: vec!["adult#003".into()],
        ..TwinRequest::new(data.to_path_buf(), "adult#003".into(), out.to_path_buf())
    }
}

#[test]
fn a_twin_is_fitted_loads_as_a_patient_and_runs_in_closed_loop() {
    let tmp = tempfile::tempdir().expect("tmp");
    let data = tmp.path().join("data");
    records(&data, 8);
    let out = tmp.path().join("twin");
    let catalog = Catalog::embedded();
    let s = identify(&catalog, &small_request(&data, &out)).expect("twin");
    // the true patient is left out of the population: the base is another one
    assert_ne!(s.twin.members[0].base, "adult#003");
    let b = &s.bases[0];
    // Nelder–Mead keeps the best vertex, and the unfitted base is its first
    assert!(b.train_rmse_mg_dl <= b.unfitted_train_rmse_mg_dl, "{b:?}");
    assert!(b.holdout_rmse_mg_dl.is_finite() && b.holdout_rmse_mg_dl > 0.0);
    assert_eq!((s.training_days, s.holdout_days), (6.0, 2.0));
    assert!(s.twin.members.len() >= 2);
    assert!(s.twin.members[1].days.starts_with("bootstrap"));
    // the person's facts are the records', not the base's
    let truth = catalog.patient("adult#003").expect("p");
    assert_eq!(s.twin.person.body_weight_kg, truth.model.body_weight_kg);
    assert_eq!(s.twin.person.carb_ratio_g_per_u, truth.carb_ratio_g_per_u);
    assert_eq!(s.twin.seed_index, truth.index, "twin and truth draw the same meals");
    // read back as written (serde_json parses a float to within an ulp)
    let back = TwinFile::load(&out).expect("load");
    assert_eq!(
        (&back.person, back.seed_index, back.members.len()),
        (&s.twin.person, s.twin.seed_index, s.twin.members.len())
    );
    for (a, b) in back.members.iter().zip(&s.twin.members) {
        for (p, f) in &b.factors {
            assert!((a.factors[p] / f - 1.0).abs() < 1e-14, "{p:?}");
        }
    }
    assert!(std::fs::read_to_string(out.join("report.md")).expect("report").contains("| 1 | bootstrap 1 |"));
    // a patient for every command: member 0 and member 1 in closed loop
    let twin0 = format!("twin:{}", out.display());
    let p = catalog.patient(&twin0).expect("member 0");
    assert_eq!(p.name, "adult#003", "a checkpoint trained on the records matches the twin");
    assert!((p.basal_u_per_min() - s.twin.person.basal_u_per_min).abs() < 1e-12);
    let sim = SimConfig::default();
    for name in [twin0.clone(), format!("{twin0}@1")] {
        let r = evaluate(&catalog, &sim, 1, &name, 9, 1, &[EvalPolicy::Basal, EvalPolicy::Pid { target_mg_dl: 140.0 }])
            .expect("closed loop on the twin");
        assert_eq!(r.len(), 2);
        assert!(r.iter().all(|e| e.reward.is_finite() && e.metrics.mean_cgm_mg_dl > 40.0), "{r:?}");
    }
    // the twin keeps the records' 8 whole days of meals, and eats them in closed loop
    let meals = s.twin.meals.as_ref().expect("recorded days");
    assert_eq!(meals.days, 8);
    let days = sim_server::scenario::RecordedDays::load(&out.join(&meals.file)).expect("meals.csv");
    assert_eq!(days.len(), 8);
    let recorded: f64 =
        load_data(&data, "adult#003").expect("data").transitions.carbs_g.iter().map(|&g| f64::from(g)).sum();
    assert!((meals.carbs_per_day_g * 8.0 - recorded).abs() < 1e-6, "every recorded gram kept");
    let scenario = trainer::twin::meals::scenario_of(&back, &out).expect("a scenario");
    assert_eq!((scenario.kind, scenario.file.clone()), (ScenarioKind::RecordedDays, Some(out.join("meals.csv"))));
    let older = TwinFile { meals: None, ..back.clone() };
    assert!(trainer::twin::meals::scenario_of(&older, &out).is_none(), "a twin without days eats the run's scenario");
    let on_records = SimConfig { scenario, ..SimConfig::default() };
    let r = evaluate(&catalog, &on_records, 2, &twin0, 9, 1, &[EvalPolicy::Basal]).expect("the twin on its days");
    assert!(r[0].reward.is_finite() && r[0].metrics.mean_cgm_mg_dl > 40.0, "{r:?}");
    // an unknown member is named
    let e = catalog.patient(&format!("{twin0}@9")).unwrap_err().to_string();
    assert!(e.contains("not 9"), "{e}");
}

#[test]
fn too_few_days_no_carbs_and_unknown_exclusions_are_refused() {
    let tmp = tempfile::tempdir().expect("tmp");
    let data = tmp.path().join("data");
    records(&data, 4);
    let catalog = Catalog::embedded();
    let e = identify(&catalog, &small_request(&data, &tmp.path().join("t"))).unwrap_err().to_string();
    assert!(e.contains("a twin needs at least 5 days"), "{e}");
    assert!(!tmp.path().join("t").join("twin.json").exists(), "no twin from too few days");
    // no carbohydrate entries: meal absorption cannot be fitted
    let mut d = load_data(&data, "adult#003").expect("data");
    d.transitions.carbs_g.iter_mut().for_each(|c| *c = 0.0);
    let replay = Replay::new(&d.transitions, 480);
    let e = refuse_unfit_records("me", &replay, replay.windows(), 8.0, 0.0).unwrap_err().to_string();
    assert!(e.contains("no carbohydrate entries"), "{e}");
    let request = TwinRequest { exclude: vec!["adult#011".into()], ..small_request(&data, &tmp.path().join("t")) };
    let e = format!("{:#}", identify(&catalog, &request).unwrap_err());
    assert!(e.contains("--exclude adult#011"), "{e}");
}

#[test]
fn the_replay_of_the_true_patient_tracks_its_records() {
    // the records' own patient, unfitted, replays its CGM to the sensor's noise: the
    // replay gives the model the inputs the simulator gave it
    let tmp = tempfile::tempdir().expect("tmp");
    let data = tmp.path().join("data");
    records(&data, 2);
    let d = load_data(&data, "adult#003").expect("data");
    let replay = Replay::new(&d.transitions, 480);
    assert_eq!(replay.windows(), 2);
    let truth = Catalog::embedded().patient("adult#003").expect("p");
    let errors = replay.errors(&truth, &[true, true]).expect("replay");
    let rmse = (errors.iter().map(|e| e.sse).sum::<f64>() / errors.iter().map(|e| e.n as f64).sum::<f64>()).sqrt();
    assert!(rmse < 15.0, "RMSE {rmse} mg/dL");
    let (sim, cgm) = replay.trace(&truth, 1).expect("trace");
    assert_eq!(sim.len(), cgm.len());
}
