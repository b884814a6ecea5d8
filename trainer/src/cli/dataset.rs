//! `trainer dataset`: a patient's own Nightscout records as the project's offline dataset.

use anyhow::{bail, Result};

use crate::cli::args::DatasetArgs;
use trainer::data::own_records::{import_and_build, BuildOptions, RecordFiles};

pub fn dataset(a: DatasetArgs) -> Result<()> {
    let files = RecordFiles { entries: a.nightscout, treatments: a.treatments, profile: a.profile, units: a.units };
    let opts = BuildOptions {
        patient: a.patient,
        weight_kg: a.weight_kg,
        max_basal_u_per_h: a.max_basal,
        min_episode_steps: a.min_episode_steps,
        sources: Vec::new(),
    };
    let s = import_and_build(&files, &opts, &a.out)?;
    println!(
        "dataset: {} transitions in {} episodes → {} (action range [0, {:.4}] U/min; where each value came from: {}/dataset.json)",
        s.rows,
        s.episodes,
        s.file.display(),
        s.action_max_u_per_min,
        a.out.display()
    );
    Ok(())
}

#[allow(clippy::too_many_arguments)]
pub fn judge_offline(
    data: &std::path::Path,
    patient: &str,
    policies: &[String],
    prior: Option<&std::path::Path>,
    reward: &str,
    holdout: f64,
    epochs: usize,
    gamma: f64,
    seed: u64,
) -> Result<()> {
    use trainer::evaluate::offline::{holdout_start, judge, markdown, OfflineConfig, OfflinePolicy};
    let d = trainer::data::load_data(data, patient)?;
    let policies =
        policies.iter().map(|p| p.parse::<OfflinePolicy>().map_err(anyhow::Error::msg)).collect::<Result<Vec<_>>>()?;
    let rewards: Vec<f32> = match reward {
        "magni" => d.transitions.reward.clone(),
        r => match r.strip_prefix("model:") {
            Some(dir) => trainer::learn::RewardModel::load(std::path::Path::new(dir))?.label_all(&d.transitions)?,
            None => bail!("--reward {r}: use magni or model:DIR (a reward model's folder)"),
        },
    };
    let config = OfflineConfig { holdout_fraction: holdout, gamma, epochs, seed, ..OfflineConfig::default() };
    let held = d.transitions.len() - holdout_start(&d.transitions, holdout)?;
    let judgements = judge(&d, &rewards, &policies, prior, &config)?;
    print!("{}", markdown(&judgements, held, reward));
    for j in &judgements {
        tracing::info!("{}", serde_json::to_string(j)?);
    }
    Ok(())
}
