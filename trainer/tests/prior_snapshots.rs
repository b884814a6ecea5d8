//! π_priori's snapshots (`trainer prior-curve`) are the networks of separate runs of that
//! many epochs, bit for bit: the batch stream and the agent carry over between segments.

use sim_server::{Catalog, SimConfig};
use trainer::data::demonstrator::generate_demonstrator_data;
use trainer::data::load_data;
use trainer::learn::stages::{train_prior, train_prior_snapshots};
use trainer::learn::TrainConfig;

#[test]
fn snapshots_equal_separate_runs_of_their_epochs() {
    let dir = tempfile::tempdir().expect("tmp");
    let data_dir = dir.path().join("data");
    let catalog = Catalog::embedded();
    generate_demonstrator_data(&catalog, "adult#003", 600, 4, SimConfig::default(), &data_dir).expect("data");
    let data = load_data(&data_dir, "adult#003").expect("load");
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
        train_prior(&data, &config, 7, &single).expect("single run");
        for file in ["actor.bin", "critic.bin"] {
            let a = std::fs::read(snapshot.join(file)).expect("snapshot");
            assert_eq!(a, std::fs::read(single.join(file)).expect("single"), "epoch {e}: {file}");
        }
    }
}
