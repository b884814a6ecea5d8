//! The cohort engine: determinism across thread counts, lockstep ≡ free-running, the
//! fail-safe on invalid doses, termination, and datasets byte-identical across threads.

use sim_server::cohort::Cohort;
use sim_server::controller::{BasalController, FLAG_EPISODE_START};
use sim_server::generate::{generate, with_threads, GenerateRequest};
use sim_server::{Catalog, SimConfig, Transition};

fn short_episodes() -> SimConfig {
    let mut c = SimConfig::default();
    c.episode.days = 1;
    c
}

fn free_running(threads: usize, ticks: u64) -> Vec<Vec<Transition>> {
    let catalog = Catalog::embedded();
    let patients = catalog.select("adolescent#006,adult#003,child#004,child#009").expect("patients");
    with_threads(Some(threads), || {
        let mut cohort = Cohort::new(&catalog, short_episodes(), &patients, 1, 42).expect("cohort");
        let mut controllers = cohort.demonstrators();
        let mut sinks = vec![Vec::new(); patients.len()];
        cohort.run(ticks, &mut controllers, &mut sinks, &|_| {}).expect("run");
        sinks
    })
    .expect("pool")
}

#[test]
fn same_seed_same_transitions_whatever_the_thread_count() {
    let one = free_running(1, 700);
    let two = free_running(2, 700);
    assert_eq!(one, two);
    // episodes are one day: the 480th transition is truncated and the next starts anew
    let t = &one[1];
    assert!(t[479].truncated && !t[478].truncated);
    assert_eq!((t[480].episode, t[480].step), (1, 0));
    assert!(t[699].truncated, "the data's last transition is marked truncated");
    // a different patient sees different noise
    assert_ne!(one[0][10].cgm_mg_dl - one[0][10].bg_mg_dl, one[1][10].cgm_mg_dl - one[1][10].bg_mg_dl);
}

#[test]
fn lockstep_equals_free_running() {
    let catalog = Catalog::embedded();
    let patients = catalog.select("adolescent#006,adult#003,child#004,child#009").expect("patients");
    let mut cohort = Cohort::new(&catalog, short_episodes(), &patients, 1, 42).expect("cohort");
    let mut controllers = cohort.demonstrators();
    let mut lockstep = vec![Vec::new(); patients.len()];
    for tick in 0..700 {
        let obs = cohort.observations();
        if tick == 0 {
            assert!(obs.iter().all(|o| o.flags & FLAG_EPISODE_START != 0));
        }
        let doses: Vec<f64> = obs.iter().zip(controllers.iter_mut()).map(|(o, c)| c.act(o)).collect();
        for (i, t) in cohort.step(&doses).expect("step").into_iter().enumerate() {
            lockstep[i].push(t);
        }
    }
    let free = free_running(2, 700);
    for (a, b) in lockstep.iter().zip(&free) {
        assert_eq!(a[..699], b[..699]);
        assert_eq!(a[699].next_state, b[699].next_state);
    }
}

#[test]
fn invalid_doses_fall_back_to_the_scheduled_basal() {
    let catalog = Catalog::embedded();
    let patients = catalog.select("adult#003").expect("p");
    let mut cohort = Cohort::new(&catalog, SimConfig::default(), &patients, 3, 1).expect("cohort");
    let basal = patients[0].basal_u_per_min();
    let max = cohort.slots()[0].action_max_u_per_min();
    let t = cohort.step(&[f64::NAN, -0.01, max * 2.0]).expect("step");
    for tr in &t {
        assert!(tr.dose_fallback);
        assert_eq!(tr.action_u_per_min, basal);
    }
    let t = cohort.step(&[0.0, basal, max]).expect("step");
    assert!(t.iter().all(|tr| !tr.dose_fallback));
    assert_eq!(cohort.slots()[0].dose_fallbacks(), 1);
    // copies of one patient are independent draws
    assert_ne!(t[0].cgm_mg_dl - t[0].bg_mg_dl, t[1].cgm_mg_dl - t[1].bg_mg_dl);
}

#[test]
fn overdose_terminates_below_ten_mg_dl() {
    let catalog = Catalog::embedded();
    let patients = catalog.select("child#004").expect("p");
    let mut cohort = Cohort::new(&catalog, SimConfig::default(), &patients, 1, 1).expect("cohort");
    let max = cohort.slots()[0].action_max_u_per_min();
    let mut steps = 0;
    loop {
        let t = cohort.step(&[max]).expect("step").remove(0);
        steps += 1;
        if t.terminated {
            assert!(t.bg_mg_dl < 10.0 && !t.truncated);
            break;
        }
        assert!(steps < 4800, "9 x basal all day must end the episode");
    }
    assert_eq!(cohort.slots()[0].episode(), 1);
}

#[test]
fn dataset_bytes_identical_with_one_and_two_threads() {
    let catalog = Catalog::embedded();
    let dir = tempfile::tempdir().expect("tmp");
    let run = |threads: usize, name: &str| {
        let request = GenerateRequest {
            patients: catalog.select("adolescent#006,adult#003,child#004").expect("p"),
            copies: 1,
            samples: 1500,
            seed: 7,
            out_dir: dir.path().join(name),
            overwrite: false,
            config: short_episodes(),
        };
        with_threads(Some(threads), || generate(&catalog, &request, &|_| {})).expect("pool").expect("generate");
        request.out_dir
    };
    let (a, b) = (run(1, "one"), run(2, "two"));
    for file in ["adolescent_006.csv", "adult_003.csv", "child_004.csv", "dataset.json"] {
        let (x, y) = (std::fs::read(a.join(file)).expect("a"), std::fs::read(b.join(file)).expect("b"));
        assert!(x == y, "{file} differs between 1 and 2 threads");
    }
    let text = std::fs::read_to_string(a.join("adult_003.csv")).expect("csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert_eq!(header.len(), 3 + 21 + 2 + 21 + 2 + 5);
    assert_eq!(lines.count(), 1500);
    // rerunning into a folder that holds a dataset is refused
    let again = GenerateRequest {
        patients: catalog.select("adult#003").expect("p"),
        copies: 1,
        samples: 10,
        seed: 7,
        out_dir: a.clone(),
        overwrite: false,
        config: SimConfig::default(),
    };
    let e = generate(&catalog, &again, &|_| {}).unwrap_err().to_string();
    assert!(e.contains("--force"), "{e}");
}
