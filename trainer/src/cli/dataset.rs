//! `trainer dataset`: a patient's own Nightscout records as the project's offline dataset.

use anyhow::{bail, Context, Result};

use crate::cli::args::DatasetArgs;
use trainer::data::nightscout::{format_iso_utc, import_in};
use trainer::data::own_records::{build_dataset, BuildOptions};
use trainer::data::profile::Profiles;

pub fn dataset(a: DatasetArgs) -> Result<()> {
    if a.out.join(sim_server::dataset::SIDECAR).exists() {
        bail!("{} already holds a dataset; choose another --out or remove it", a.out.display());
    }
    let profile_text =
        std::fs::read_to_string(&a.profile).with_context(|| format!("reading {}", a.profile.display()))?;
    let source = a.profile.display().to_string();
    // the time zone for times without an offset comes from the profile; the switches from
    // the treatments
    let tz = Profiles::parse(&profile_text, &source, &[])?.default_tz().clone();
    let import = import_in(&a.nightscout, Some(&a.treatments), a.units, &tz)?;
    let profiles = Profiles::parse(&profile_text, &source, &import.switches)?;
    let r = &import.report;
    eprintln!(
        "dataset: imported {} readings ({}; {} duplicates, {} out of order, {} non-CGM entries skipped), {} treatments ({} duplicates, {} skipped), {} profile records, {} profile switches",
        r.readings, r.units, r.duplicate_readings, r.out_of_order, r.skipped_entries, r.treatments,
        r.duplicate_treatments, r.skipped_treatments, profiles.records.len(), profiles.switches.len()
    );
    let opts = BuildOptions {
        patient: a.patient,
        weight_kg: a.weight_kg,
        max_basal_u_per_h: a.max_basal,
        min_episode_steps: a.min_episode_steps,
        sources: vec![a.nightscout, a.treatments, a.profile],
    };
    let s = build_dataset(&import, &profiles, &opts, &a.out)?;
    for g in &s.gaps {
        eprintln!(
            "dataset: gap {} → {} ({} min) ends an episode",
            format_iso_utc(g.from_ms),
            format_iso_utc(g.to_ms),
            (g.to_ms - g.from_ms) / 60_000
        );
    }
    for (t, n) in &s.short_stretches {
        eprintln!("dataset: left out {n} transitions from {} (shorter than --min-episode-steps)", format_iso_utc(*t));
    }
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
    if !(gamma > 0.0 && gamma < 1.0) {
        bail!("--gamma {gamma}: the discount is between 0 and 1");
    }
    let d = trainer::data::load_data(data, patient)?;
    let sidecar = trainer::data::load_sidecar(data)?;
    let basal = sidecar.patients.iter().find(|p| p.patient == d.transitions.patient).map_or(0.0, |p| p.basal_u_per_min);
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
    let judgements = judge(&d, &rewards, basal, &policies, prior, &config)?;
    print!("{}", markdown(&judgements, held, reward));
    for j in &judgements {
        eprintln!("{}", serde_json::to_string(j)?);
    }
    Ok(())
}
