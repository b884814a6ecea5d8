//! π_priori's snapshots (`trainer prior-curve`) are the networks of separate runs of that
//! many epochs, bit for bit: the batch stream and the agent carry over between segments;
//! and the members of a tuning ensemble are the networks of separate tunings.

use std::path::{Path, PathBuf};

use sim_server::{Catalog, SimConfig};
use trainer::data::demonstrator::generate_demonstrator_data;
use trainer::data::{load_data, PatientData};
use trainer::learn::config::TuneCritics;
use trainer::learn::stages::{train_prior, train_prior_snapshots, tune};
use trainer::learn::{Lambda, TrainConfig};

/// 600 demonstrator transitions of adult#003 (data seed `seed`) under `dir/data`.
fn small_data(dir: &Path, seed: u64) -> PatientData {
    let data_dir = dir.join("data");
    generate_demonstrator_data(&Catalog::embedded(), "adult#003", 600, seed, SimConfig::default(), &data_dir)
        .expect("data");
    load_data(&data_dir, "adult#003").expect("load")
}

/// Data of `data_seed`, a small config tuning for `tune_epochs`, and its π_priori (2 epochs,
/// seed 3) under `dir/prior`.
fn tuning_setup(dir: &Path, data_seed: u64, tune_epochs: usize) -> (PatientData, TrainConfig, PathBuf) {
    let data = small_data(dir, data_seed);
    let mut config = TrainConfig::default();
    config.td3bc.hidden = vec![16, 16];
    config.prior_epochs = 2;
    config.tune_epochs = tune_epochs;
    let prior = dir.join("prior");
    train_prior(&data, &config, 3, &prior, None).expect("prior");
    (data, config, prior)
}

#[test]
fn snapshots_equal_separate_runs_of_their_epochs() {
    let dir = tempfile::tempdir().expect("tmp");
    let data = small_data(dir.path(), 4);
    let mut config = TrainConfig::default();
    config.td3bc.hidden = vec![8, 8];
    config.prior_epochs = 3;
    let (summary, snapshots) =
        train_prior_snapshots(&data, &config, 7, &[1, 3, 5, 0], &dir.path().join("snap")).expect("snapshots");
    let epochs: Vec<usize> = snapshots.iter().map(|s| s.0).collect();
    assert_eq!(epochs, [1, 3], "snapshots inside the budget, and the budget itself");
    assert_eq!(summary.epochs.iter().map(|l| l.epoch).collect::<Vec<_>>(), [1, 2, 3]);
    for (e, snapshot) in &snapshots {
        config.prior_epochs = *e;
        let single = dir.path().join(format!("single-{e}"));
        train_prior(&data, &config, 7, &single, None).expect("single run");
        for file in ["actor.bin", "critic.bin"] {
            let a = std::fs::read(snapshot.join(file)).expect("snapshot");
            assert_eq!(a, std::fs::read(single.join(file)).expect("single"), "epoch {e}: {file}");
        }
    }
}

/// `trainer tune --lambda 0.5,1,2.5`: each member of the ensemble is the checkpoint a run of
/// its λ alone writes, bit for bit, on one thread and on two.
#[test]
fn ensemble_members_equal_separate_tunings() {
    let dir = tempfile::tempdir().expect("tmp");
    let (data, config, prior) = tuning_setup(dir.path(), 5, 3);
    // any per-row reward will do: a smooth function of glucose
    let rewards: Vec<f32> =
        data.transitions.state.iter().map(|s| (1.0 - ((s[0] - 120.0) / 80.0).powi(2)).clamp(-1.0, 1.0)).collect();
    let lambdas: Vec<Lambda> = ["0.5", "1", "2.5"].iter().map(|l| l.parse().expect("λ")).collect();
    for threads in [1, 2] {
        let members: Vec<(Lambda, PathBuf)> =
            lambdas.iter().map(|&l| (l, dir.path().join(format!("ensemble-{threads}-{l}")))).collect();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        let summaries = pool.install(|| tune(&data, &prior, &rewards, &members, &config, 9, None)).expect("ensemble");
        assert_eq!(summaries.len(), 3);
        for (lambda, member_dir) in &members {
            let single = dir.path().join(format!("single-{lambda}"));
            if !single.exists() {
                tune(&data, &prior, &rewards, &[(*lambda, single.clone())], &config, 9, None).expect("single");
            }
            for file in ["actor.bin", "critic.bin"] {
                let a = std::fs::read(member_dir.join(file)).expect("member");
                assert_eq!(
                    a,
                    std::fs::read(single.join(file)).expect("single"),
                    "λ = {lambda}, {threads} threads: {file}"
                );
            }
        }
    }
}

/// `tune_critics = "fresh"` and `"fitted"`: the critics start from other weights (the tuned critics differ
/// from a tuning that starts from π_priori's), the actor still from π_priori and anchored to
/// it (λ = 0 gives π_priori's actor back bit for bit), and the default configuration's JSON
/// (what checkpoints record and sweep caches hash) does not mention the option.
#[test]
fn fresh_critics_leave_the_actor_anchored_to_the_prior() {
    let dir = tempfile::tempdir().expect("tmp");
    let (data, config, prior) = tuning_setup(dir.path(), 6, 2);
    // the paper's tuning (the slider has its own start, `slider.critics`)
    let mut config = config.paper_tuning();
    assert!(!serde_json::to_string(&config).expect("json").contains("tune_critics"));
    let rewards: Vec<f32> = data.transitions.state.iter().map(|s| ((s[0] - 140.0) / 100.0).clamp(-1.0, 1.0)).collect();
    let lambda = |l: &str| l.parse::<Lambda>().expect("λ");
    let spec = dir.path().join("spec");
    tune(&data, &prior, &rewards, &[(lambda("1"), spec.clone())], &config, 9, None).expect("spec");
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).expect("weights");
    for (critics, name) in [(TuneCritics::Fresh, "fresh"), (TuneCritics::Fitted, "fitted")] {
        config.tune_critics = critics;
        assert!(serde_json::to_string(&config).expect("json").contains(&format!(r#""tune_critics":"{name}""#)));
        let (one, zero) = (dir.path().join(format!("{name}-1")), dir.path().join(format!("{name}-0")));
        tune(&data, &prior, &rewards, &[(lambda("1"), one.clone()), (lambda("0"), zero.clone())], &config, 9, None)
            .expect(name);
        assert_ne!(read(&one, "critic.bin"), read(&spec, "critic.bin"), "{name}: the critics started elsewhere");
        assert_eq!(read(&zero, "actor.bin"), read(&prior, "actor.bin"), "{name}, λ = 0: π_priori's actor");
        assert_ne!(read(&one, "actor.bin"), read(&prior, "actor.bin"), "{name}");
    }
}

/// The fitted critics' target: the discounted return to the episode's end, the episode's
/// mean reward going on past a truncation, nothing past a termination.
#[test]
fn monte_carlo_returns_sum_to_the_episode_end() {
    let mut t = trainer::data::Transitions::default();
    for (e, terminated) in [(0, false), (0, false), (1, false), (1, true)] {
        t.episode.push(e);
        t.terminated.push(terminated);
        t.action.push(0.0);
    }
    let g = trainer::learn::stages::monte_carlo_returns(&t, &[1.0, 3.0, 2.0, 4.0], 0.5);
    // episode 0 truncated: mean 2 for ever after its last row is 2 / (1 − 0.5) = 4
    assert_eq!(g, [1.0 + 0.5 * (3.0 + 0.5 * 4.0), 3.0 + 0.5 * 4.0, 2.0 + 0.5 * 4.0, 4.0]);
}

/// The checkpoint bytes and the losses of every epoch (not their clock).
fn outcome(dir: &Path, logs: &[trainer::learn::td3bc::EpochLog]) -> (Vec<String>, Vec<[f64; 3]>) {
    let digest = |f: &str| sim_server::commit::FileDigest::of(&std::fs::read(dir.join(f)).expect("weights")).fnv1a64;
    (
        vec![digest("actor.bin"), digest("critic.bin")],
        logs.iter().map(|l| [l.critic_loss, l.actor_loss, l.mean_abs_q]).collect(),
    )
}

/// A training stopped after some epochs goes on from its saved state and ends with the
/// checkpoints and epoch losses of an uninterrupted run, bit for bit — π_priori and a
/// tuning ensemble; a state of other Q weights, or a damaged one, is not resumed (the
/// training starts over and still ends where the uninterrupted run does).
#[test]
fn a_stopped_training_goes_on_from_its_state_to_the_uninterrupted_result() {
    use std::time::Duration;
    use trainer::learn::resume::{self, Resume};
    let dir = tempfile::tempdir().expect("tmp");
    let d = dir.path();
    let (data, mut config, prior) = tuning_setup(d, 7, 4);
    let every_epoch = |name: &str| Resume { dir: d.join(name), every: Duration::ZERO };

    // π_priori: 4 epochs in one go, against 3 (a stop: the state of epoch 2 is left, the
    // last epoch's is never written) and then the budget of 4 from that state
    config.prior_epochs = 4;
    let whole = train_prior(&data, &config, 3, &d.join("prior-whole"), None).expect("whole");
    let state = every_epoch("prior-state");
    config.prior_epochs = 3;
    let stopped = train_prior(&data, &config, 3, &d.join("prior-stopped"), Some(&state)).expect("stopped");
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(state.dir.join("state.json")).expect("state")).expect("json");
    assert_eq!(meta["epochs_done"], 2, "the state of the last epoch before the budget's");
    config.prior_epochs = 4;
    let resumed = train_prior(&data, &config, 3, &d.join("prior-resumed"), Some(&state)).expect("resumed");
    assert_eq!(resumed.epochs.iter().map(|l| l.epoch).collect::<Vec<_>>(), [1, 2, 3, 4]);
    // the first two epochs were read from the state, not trained again: their clock is
    // the stopped run's, to the bit
    let clock =
        |logs: &[trainer::learn::td3bc::EpochLog]| logs[..2].iter().map(|l| l.wall_s.to_bits()).collect::<Vec<_>>();
    assert_eq!(clock(&resumed.epochs), clock(&stopped.epochs));
    assert_eq!(outcome(&d.join("prior-resumed"), &resumed.epochs), outcome(&d.join("prior-whole"), &whole.epochs));
    state.clear();
    assert!(!state.dir.exists());

    // a tuning ensemble of two λ, the same way
    let rewards: Vec<f32> = data.transitions.state.iter().map(|s| ((s[0] - 150.0) / 90.0).clamp(-1.0, 1.0)).collect();
    let members = |name: &str| -> Vec<(Lambda, PathBuf)> {
        ["0.5", "2.5"].iter().map(|l| (l.parse().expect("λ"), d.join(format!("{name}-{l}")))).collect()
    };
    let whole = tune(&data, &prior, &rewards, &members("whole"), &config, 9, None).expect("whole");
    let state = every_epoch("tune-state");
    config.tune_epochs = 3;
    let stopped = tune(&data, &prior, &rewards, &members("stopped"), &config, 9, Some(&state)).expect("stopped");
    config.tune_epochs = 4;
    let resumed = tune(&data, &prior, &rewards, &members("resumed"), &config, 9, Some(&state)).expect("go on");
    for (k, ((_, w), (_, r))) in members("whole").iter().zip(&members("resumed")).enumerate() {
        assert_eq!(outcome(r, &resumed[k].epochs), outcome(w, &whole[k].epochs), "member {k}");
        assert_eq!(clock(&resumed[k].epochs), clock(&stopped[k].epochs), "member {k} resumed, not retrained");
    }

    // a damaged state starts the tuning over, to the same result …
    std::fs::write(state.dir.join("state.bin"), b"torn").expect("damage");
    let over = tune(&data, &prior, &rewards, &members("over"), &config, 9, Some(&state)).expect("over");
    for (k, ((_, w), (_, o))) in members("whole").iter().zip(&members("over")).enumerate() {
        assert_eq!(outcome(o, &over[k].epochs), outcome(w, &whole[k].epochs), "member {k}");
        assert_ne!(clock(&over[k].epochs), clock(&resumed[k].epochs), "member {k} trained again");
    }
    // … and the state is the ensemble's: another set of Q weights does not take it (λ = 2.5's
    // networks would otherwise go on as λ = 1's)
    let other: Vec<(Lambda, PathBuf)> =
        ["0.5", "1"].iter().map(|l| (l.parse().expect("λ"), d.join(format!("other-{l}")))).collect();
    let alone = d.join("alone-1");
    let single = tune(&data, &prior, &rewards, &[(other[1].0, alone.clone())], &config, 9, None).expect("alone");
    let both = tune(&data, &prior, &rewards, &other, &config, 9, Some(&state)).expect("other λ");
    assert_eq!(outcome(&other[1].1, &both[1].epochs), outcome(&alone, &single[0].epochs));
    assert_ne!(clock(&both[1].epochs), clock(&resumed[1].epochs), "trained, not read from λ = 2.5's state");
    let agents = vec![trainer::learn::fast::FastAgent::new(config.td3bc.clone(), 0)];
    let why = resume::load(&state, "not its fingerprint", &mut agents.clone(), &[1.0], 4).expect_err("foreign");
    assert!(why.contains("another training"), "{why}");
}
