//! `trainer collect`: one collection run over the three processes. It writes the resolved
//! config into the output folder, launches `sim-server serve` and `controller serve` on it
//! as child processes, records the transitions itself, waits for the run to end, stops its
//! children and summarises the run.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use controller::service::ServiceSummary;
use serde::de::DeserializeOwned;
use serde::Serialize;
use sim_server::run_config::ServeConfig;
use sim_server::serve::ServeSummary;
use sim_server::Catalog;

use crate::data::record::{controller_label, record, RecordSummary};

/// What a collection run did.
#[derive(Debug, Clone, Serialize)]
pub struct CollectSummary {
    /// Ticks simulated.
    pub ticks: u64,
    /// Patients in the cohort.
    pub patients: usize,
    /// The recording.
    pub record: RecordSummary,
    /// The simulator's own summary (its last stdout line).
    pub simulator: ServeSummary,
    /// The controller's own summary.
    pub controller: ServiceSummary,
    /// Wall time, s.
    pub wall_s: f64,
    /// Recorded transitions per second of wall time.
    pub transitions_per_s: f64,
}

/// Where the `sim-server` and `controller` executables are: `PAINT_BIN_DIR`, else the
/// folder of this executable (cargo puts every workspace binary there).
pub fn bin_dir() -> anyhow::Result<PathBuf> {
    if let Some(dir) = std::env::var_os("PAINT_BIN_DIR") {
        return Ok(dir.into());
    }
    let exe = std::env::current_exe().context("locating the trainer executable")?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

fn executable(dir: &Path, name: &str) -> anyhow::Result<PathBuf> {
    let path = dir.join(name);
    if !path.is_file() {
        bail!(
            "{} not found: build every binary first (cargo build --release --workspace) or set PAINT_BIN_DIR",
            path.display()
        );
    }
    Ok(path)
}

/// Kills a child on drop, so an error never leaves a process behind.
struct Guard(Option<Child>);

impl Guard {
    /// Waits for the child to exit and reads the summary it printed as its last line.
    fn wait<T: DeserializeOwned>(mut self, name: &str, timeout: Duration) -> anyhow::Result<T> {
        let mut child = self.0.take().context("child already taken")?;
        let until = Instant::now() + timeout;
        let status = loop {
            if let Some(status) = child.try_wait()? {
                break status;
            }
            if Instant::now() > until {
                let _ = child.kill();
                let _ = child.wait();
                bail!("{name} did not exit within {} s after the run; it was stopped", timeout.as_secs());
            }
            std::thread::sleep(Duration::from_millis(1)); // waiting for process exit, not a cycle loop
        };
        let mut out = String::new();
        if let Some(mut stdout) = child.stdout.take() {
            use std::io::Read;
            let _ = stdout.read_to_string(&mut out);
        }
        if !status.success() {
            bail!("{name} exited with {status}; its messages are above");
        }
        let last = out.lines().last().unwrap_or("");
        serde_json::from_str(last).with_context(|| format!("{name} printed no summary (last line: '{last}')"))
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Runs a collection for `config` into `out_dir`.
pub fn collect(
    config: &ServeConfig,
    catalog: &Catalog,
    out_dir: &Path,
    overwrite: bool,
    policy: &str,
) -> anyhow::Result<CollectSummary> {
    let bins = bin_dir()?;
    let sim = executable(&bins, "sim-server")?;
    let ctl = executable(&bins, "controller")?;
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let config_path = out_dir.join("run.toml");
    std::fs::write(&config_path, config.to_toml()).with_context(|| format!("writing {}", config_path.display()))?;
    let start = Instant::now();
    let spawn = |exe: &Path, args: &[&str]| -> anyhow::Result<Guard> {
        let child = Command::new(exe)
            .args(args)
            .arg("--config")
            .arg(&config_path)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting {}", exe.display()))?;
        Ok(Guard(Some(child)))
    };
    let mut children: Option<(Guard, Guard)> = None;
    let label = controller_label(policy);
    let record = record(config, catalog, out_dir, overwrite, &label, || {
        children = Some((spawn(&sim, &["serve"])?, spawn(&ctl, &["serve", "--policy", policy])?));
        Ok(())
    })?;
    let (sim_child, ctl_child) = children.context("the recorder never started its children")?;
    let grace = Duration::from_secs_f64(config.run.idle_timeout_s + 5.0);
    let simulator = sim_child.wait("sim-server", grace)?;
    let controller = ctl_child.wait("controller", grace)?;
    let wall_s = start.elapsed().as_secs_f64();
    Ok(CollectSummary {
        ticks: record.ticks_received,
        patients: config.slots(catalog)?.len(),
        transitions_per_s: record.transitions_received as f64 / wall_s,
        record,
        simulator,
        controller,
        wall_s,
    })
}
