//! The sweep commands: `sweep` (run a grid locally or emit it for Slurm), `trial` (one
//! trial, what each worker runs), `sweep-report` and `campaign` (chains of sweeps).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use trainer::learn::Profile;
use trainer::sweep::pool::claim_job;
use trainer::sweep::{emit_slurm, report as write_report, run_job, run_local, SweepFile, Trial};

pub fn sweep(
    file: &Path,
    profile: Profile,
    workers: Option<usize>,
    out: Option<PathBuf>,
    patients: Option<Vec<String>>,
    seeds: Option<Vec<u64>>,
    emit: Option<(super::EmitEngine, PathBuf)>,
) -> Result<()> {
    let sweep = SweepFile::load(file)?;
    let expand = |dir: &Path| {
        let trials = sweep
            .expand_restricted(dir, profile, patients.as_deref(), seeds.as_deref())
            .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
        if trials.is_empty() {
            anyhow::bail!("{}: --patients / --seeds leave no trial of the grid", file.display());
        }
        Ok(trials)
    };
    let exe = std::env::current_exe()?;
    if let Some((super::EmitEngine::Slurm, into)) = emit {
        let dir = std::path::absolute(into)?;
        let trials = expand(&dir)?;
        let script = emit_slurm(&dir, &trials, &exe)?;
        println!(
            "wrote {} trial configs and {}; submit with: sbatch {}",
            trials.len(),
            script.display(),
            script.display()
        );
        return Ok(());
    }
    let dir = std::path::absolute(out.unwrap_or_else(|| PathBuf::from(format!("runs/sweep-{}", sweep.name))))?;
    let trials = expand(&dir)?;
    let workers = workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let start = std::time::Instant::now();
    let ran = run_local(&dir, &trials, workers, &exe)?;
    let hours = start.elapsed().as_secs_f64() / 3600.0;
    let rows = write_report(std::slice::from_ref(&dir), &dir.join("report"))?;
    println!(
        "ran {ran} trials in {:.1} min ({:.1} trials/hour on {workers} workers); {} rows; report in {}",
        hours * 60.0,
        if hours > 0.0 { ran as f64 / hours } else { 0.0 },
        rows.len(),
        dir.join("report").display()
    );
    Ok(())
}

pub fn trial(configs: &[PathBuf], claim: bool) -> Result<()> {
    let trials = configs
        .iter()
        .map(|config| {
            let text = std::fs::read_to_string(config).with_context(|| format!("reading {}", config.display()))?;
            serde_json::from_str::<Trial>(&text).with_context(|| {
                format!("{} is not a trial config (write them with `trainer sweep`)", config.display())
            })
        })
        .collect::<Result<Vec<_>>>()?;
    // the claim, when this process takes it, is held until the job's rows are written
    let (_claim, trials) = if claim { claim_job(&trials)? } else { (None, trials) };
    for row in run_job(&trials)? {
        println!("{}", serde_json::to_string(&row)?);
    }
    Ok(())
}

pub fn campaign(file: &Path, sync: bool, plan: bool) -> Result<()> {
    use trainer::sweep::campaign;
    let c = campaign::Campaign::load(file)?;
    match (sync, plan) {
        (_, true) => {
            print!("{}", campaign::plan(&c)?);
            Ok(())
        }
        (true, _) => campaign::sync(&c),
        _ => campaign::run(&c, &std::env::current_exe()?),
    }
}

pub fn report(dirs: &[PathBuf], out: &Path) -> Result<()> {
    let rows = write_report(dirs, out)?;
    print!("{}", std::fs::read_to_string(out.join("report.md"))?);
    println!("\n{} trials → {}/trials.csv and report.md", rows.len(), out.display());
    Ok(())
}
