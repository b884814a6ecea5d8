//! The command line: clap's structs, parsed as they are and turned into library requests
//! by [`crate::cli`]'s command functions.

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use controller::PolicySpec;
use trainer::data::nightscout::Units;
use trainer::labels::simulate::{DEFAULT_LABEL_COUNT, DEFAULT_SEGMENT_STEPS};
use trainer::labels::Preference;
use trainer::learn::config::TuneCritics;
use trainer::learn::{Lambda, Profile};

/// PAINT trainer: records datasets from the simulator service and learns PAINT's policies.
#[derive(Parser)]
#[command(name = "trainer", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
    /// -q / -v (sim_server::logging).
    #[command(flatten)]
    pub verbosity: sim_server::logging::Verbosity,
}

/// A batch system a sweep can be emitted for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EmitEngine {
    /// A Slurm job array (`sbatch`).
    Slurm,
}

#[derive(Subcommand)]
pub enum Command {
    /// Record the transitions of a running `sim-server serve` into a dataset folder.
    Record {
        /// Output folder (same layout as `sim-server generate`).
        #[arg(long)]
        out: PathBuf,
        /// The run config shared with sim-server (TOML); default: built-in.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Replace a dataset already in --out.
        #[arg(long)]
        force: bool,
        /// The policy the controller serves, for the sidecar: pid, basal or a name.
        #[arg(long, default_value = "pid")]
        controller: String,
    },
    /// Label a dataset with a simulated preference (SPEC §4) into a labels file.
    Label {
        /// Dataset folder (from `sim-server generate` or `trainer record`).
        #[arg(long)]
        data: PathBuf,
        /// Patient in the dataset, e.g. adult#003.
        #[arg(long)]
        patient: String,
        /// Preference: tir1-3, tbr1-3, cov1-3, target<T>, meal or compression.
        #[arg(long)]
        preference: Preference,
        /// Labelled samples.
        #[arg(long, default_value_t = DEFAULT_LABEL_COUNT)]
        labels: usize,
        /// Length of each contiguous labelled segment, steps.
        #[arg(long, default_value_t = DEFAULT_SEGMENT_STEPS)]
        segment_steps: usize,
        /// Fraction of labels replaced by the negated preference.
        #[arg(long, default_value_t = 0.0)]
        negated: f64,
        /// Gaussian label noise, in units of the labels' SD.
        #[arg(long, default_value_t = 0.0)]
        noise: f64,
        /// Seed of the segment choice and the faults.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output labels file (CSV: patient,episode,step,reward).
        #[arg(long)]
        out: PathBuf,
    },
    /// Train π_priori (TD3+BC on the Magni reward) and write its checkpoint.
    TrainPrior {
        #[command(flatten)]
        common: Common,
        /// Epochs over the dataset (default: the profile's).
        #[arg(long)]
        epochs: Option<usize>,
        /// Checkpoint folder to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Train the reward model on a labels file (simulated or sketched) and write its folder.
    TrainReward {
        #[command(flatten)]
        common: Common,
        /// Labels file (patient,episode,step,reward).
        #[arg(long)]
        labels: PathBuf,
        /// Accept labels outside [-1, 1] (simulated label noise).
        #[arg(long)]
        allow_outside_unit: bool,
        /// Reward-model folder to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Tune π_priori towards the reward model's labels with the safety slider λ.
    Tune {
        #[command(flatten)]
        common: Common,
        /// π_priori checkpoint folder.
        #[arg(long)]
        prior: PathBuf,
        /// Reward-model folder.
        #[arg(long)]
        reward_model: PathBuf,
        /// λ >= 0: how far the policy may move from π_priori (0 gives π_priori back); a
        /// list (`0.5,1,2.5,5`) trains every λ at once, as an ensemble on one batch stream.
        #[arg(long, value_delimiter = ',', required = true)]
        lambda: Vec<Lambda>,
        /// Epochs over the dataset (default: the profile's).
        #[arg(long)]
        epochs: Option<usize>,
        /// Checkpoint folder to write; with several λ, the folder holding one
        /// `tuned-lambda-λ` checkpoint folder per λ.
        #[arg(long)]
        out: PathBuf,
        /// With the slider: one slider per critic start (fitted, prior, fresh), trained as
        /// an ensemble into OUT/START (λ is the slider's whole range; --lambda is ignored).
        #[arg(long, value_enum, value_delimiter = ',')]
        starts: Vec<TuneCritics>,
        /// With the slider: also write the checkpoint after these epochs (OUT/epoch-N).
        #[arg(long, value_delimiter = ',')]
        snapshots: Vec<usize>,
        /// With the slider: beside it, one member tuned for each of these λ only (the
        /// benchmark of the conditioned actor), into OUT/fixed-λ, in the same ensemble.
        #[arg(long, value_delimiter = ',')]
        fixed_lambdas: Vec<f64>,
    },
    /// Evaluate policies in closed loop (SPEC §7) and write evaluation.csv and evaluation.md.
    Evaluate {
        /// Dataset the policies were trained on (its sim config and seed are used).
        #[arg(long)]
        data: PathBuf,
        /// Patient.
        #[arg(long)]
        patient: String,
        /// Policies: pid (the data's PID target), pid:TARGET, basal, checkpoint:DIR; repeatable.
        #[arg(long = "policy", required = true)]
        policies: Vec<PolicySpec>,
        /// Episodes.
        #[arg(long, default_value_t = 5)]
        episodes: u32,
        /// Days per episode.
        #[arg(long, default_value_t = 10)]
        days: u32,
        /// Training seed (the evaluation seed is 0x5EED00000000 + this).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// A slider policy's outcome along λ and its safe range, found in closed loop on the
    /// patient's simulator and written into the checkpoint: curve.csv, curve.md and PNGs.
    LambdaCurve {
        /// Dataset the policy was trained on (its sim config and seed are used).
        #[arg(long)]
        data: PathBuf,
        /// Patient.
        #[arg(long)]
        patient: String,
        /// The slider checkpoint (`trainer tune` with the default slider tuning).
        #[arg(long)]
        policy: PathBuf,
        /// The PID beside the curve: its target (mg/dL) at the setting the preference
        /// matches (a BG target's own); default the data's PID target.
        #[arg(long)]
        pid_target: Option<f64>,
        /// Points along λ, 0 and the tuned maximum included.
        #[arg(long, default_value_t = 21)]
        points: usize,
        /// Episodes per point.
        #[arg(long, default_value_t = 5)]
        episodes: u32,
        /// Days per episode.
        #[arg(long, default_value_t = 10)]
        days: u32,
        /// Training seed (the evaluation seed is 0x5EED00000000 + this).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder (default: the policy's folder).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Which way a slider moves the dose and what pulls it there, per CGM band of a
    /// dataset's states: the mean signed departure from π_priori at each --lambda, its
    /// critic's slope in the dose, and the reward model's slope in the dose at the recorded
    /// doses (with --reward-model).
    Direction {
        /// Dataset folder.
        #[arg(long)]
        data: PathBuf,
        /// Patient in the dataset.
        #[arg(long)]
        patient: String,
        /// λ (comma-separated).
        #[arg(long, value_delimiter = ',', default_value = "1,2.5,5")]
        lambda: Vec<f64>,
        /// The reward model the slider was tuned on (its folder).
        #[arg(long)]
        reward_model: Option<PathBuf>,
        /// The slider's checkpoint.
        checkpoint: PathBuf,
    },
    /// How far tuned policies depart from their π_priori over a dataset's states: mean and
    /// largest |π − π_priori| in normalised action units (a slider policy at each --lambda).
    Departure {
        /// Dataset folder.
        #[arg(long)]
        data: PathBuf,
        /// Patient in the dataset.
        #[arg(long)]
        patient: String,
        /// π_priori's checkpoint (the paper's tuned policies' anchor).
        #[arg(long)]
        prior: PathBuf,
        /// λ for slider policies (comma-separated).
        #[arg(long, value_delimiter = ',', default_value = "1")]
        lambda: Vec<f64>,
        /// Tuned checkpoints.
        #[arg(required = true)]
        checkpoints: Vec<PathBuf>,
    },
    /// The PID benchmark across targets for simulation settings (no learning): pid-table.csv
    /// and pid-table.md beside the paper's PID column.
    PidTable {
        /// Simulation settings: a preset (spec, paper) or NAME=FILE.toml; repeatable.
        #[arg(long = "sim", default_value = "spec")]
        settings: Vec<String>,
        /// Patients (comma-separated; default the paper's three median patients).
        #[arg(long, value_delimiter = ',', default_value = "adolescent#006,adult#003,child#004")]
        patients: Vec<String>,
        /// Seeds (comma-separated).
        #[arg(long, value_delimiter = ',', default_value = "0")]
        seeds: Vec<u64>,
        /// PID targets, mg/dL (comma-separated; default the paper's rows).
        #[arg(long, value_delimiter = ',', default_value = "100,120,140,144,160,180,200")]
        targets: Vec<f64>,
        /// Episodes per patient and seed.
        #[arg(long, default_value_t = 5)]
        episodes: u32,
        /// Days per episode.
        #[arg(long, default_value_t = 10)]
        days: u32,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// The whole chain for one patient: (data) → π_priori → labels → reward model → tuning → evaluation.
    Pipeline(PipelineArgs),
    /// Run a sweep file's grid of trials on a local process pool (resumable), or emit it for Slurm.
    Sweep {
        /// Sweep file (TOML; see sweeps/).
        file: PathBuf,
        /// Epoch budget (a `[train]` table in the file overrides it).
        #[arg(long, value_enum, default_value = "quick")]
        profile: Profile,
        /// Parallel trials (default: one per core; each trial trains on one thread).
        #[arg(long)]
        workers: Option<usize>,
        /// Sweep folder (results, cache, trial configs); default runs/sweep-<name>.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Restrict the grid to these patients (comma-separated).
        #[arg(long, value_delimiter = ',')]
        patients: Option<Vec<String>>,
        /// Restrict the grid to these seeds (comma-separated).
        #[arg(long, value_delimiter = ',')]
        seeds: Option<Vec<u64>>,
        /// Instead of running: `--emit slurm --into DIR` writes one config per trial and a
        /// job-array script for that batch system into DIR.
        #[arg(long, value_enum, value_name = "ENGINE", requires = "into")]
        emit: Option<EmitEngine>,
        /// The folder `--emit` writes into (the sweep folder its tasks share).
        #[arg(long, value_name = "DIR", requires = "emit")]
        into: Option<PathBuf>,
    },
    /// Run one job of a sweep from its trials' resolved configs (what each sweep worker or
    /// Slurm task runs): trials that differ only in λ, whose tunings train as one ensemble.
    Trial {
        /// Trial configs (JSON, written by `trainer sweep`).
        #[arg(required = true)]
        configs: Vec<PathBuf>,
        /// Take the job's claim first (what the local pool's jobs and each Slurm array task
        /// do): wait while another process on the sweep folder runs the job, then run only
        /// the trials left without a row.
        #[arg(long)]
        claim: bool,
    },
    /// Run a campaign file (campaigns/): chains of sweeps side by side, each resumed from the
    /// rows committed under results/, its rows copied back as they land, then the reports.
    Campaign {
        /// Campaign file (TOML; see campaigns/).
        file: PathBuf,
        /// Only copy the run folders' new rows into the committed folders and write the
        /// reports (safe while the campaign runs).
        #[arg(long, conflicts_with = "plan")]
        sync: bool,
        /// Only print each job's trials with and without rows.
        #[arg(long)]
        plan: bool,
    },
    /// Merge the results of sweep folders (from any number of machines) into tables.
    SweepReport {
        /// Sweep folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Report folder (trials.csv, report.md).
        #[arg(long)]
        out: PathBuf,
    },
    /// π_priori's closed-loop reward against its epochs, per patient and seed (resumable),
    /// to choose the epoch budgets: `curve.csv`, `curve.md` and one PNG per patient. Runs one
    /// at a time; start one per core on disjoint --patients or --seeds with the same --out.
    PriorCurve {
        /// Patients (comma-separated names or groups).
        #[arg(long, value_delimiter = ',', default_value = "adolescent#006,adult#003,child#004")]
        patients: Vec<String>,
        /// Training seeds (comma-separated).
        #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
        seeds: Vec<u64>,
        /// Epochs evaluated (comma-separated); the largest is each run's budget.
        #[arg(long, value_delimiter = ',', default_value = "10,20,30,40,60,80,150,300")]
        snapshots: Vec<usize>,
        /// Demonstrator transitions per dataset.
        #[arg(long, default_value_t = 100_000)]
        samples: u64,
        /// Evaluation episodes.
        #[arg(long, default_value_t = 5)]
        episodes: u32,
        /// Days per evaluation episode.
        #[arg(long, default_value_t = 10)]
        days: u32,
        /// Training config (TOML); its prior_epochs is replaced by the largest snapshot.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Simulation preset of the data and the evaluation: spec or paper.
        #[arg(long, default_value = "spec", value_parser = clap::builder::PossibleValuesParser::new(sim_server::config::PRESETS))]
        sim_preset: String,
        /// Output folder (resumed when it holds a curve.csv).
        #[arg(long, default_value = "runs/prior-curve")]
        out: PathBuf,
    },
    /// Time TD3+BC updates (the paper's networks, batch 256); prints one JSON line.
    BenchTd3 {
        /// Timed updates.
        #[arg(long, default_value_t = 2000)]
        updates: u64,
        /// Warm-up updates.
        #[arg(long, default_value_t = 200)]
        warmup: u64,
        /// rayon threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// The implementation: the hand-written update training uses, or burn's reference.
        #[arg(long, value_enum, default_value = "fast")]
        engine: trainer::learn::bench::Engine,
        /// Tuning mode (actor anchored to a frozen π_priori, λ = 1) instead of π_priori mode.
        #[arg(long)]
        tune: bool,
        /// Instead: time a tuning ensemble of this many λ against as many separate runs
        /// (`--updates` rounded up to whole epochs of the bench replay, per member).
        #[arg(long)]
        members: Option<usize>,
    },
    /// Draw reward labels over a glucose history in the browser (SPEC §6); the labels file
    /// feeds `train-reward --labels`.
    Sketch(SketchArgs),
    /// Build the offline dataset from a patient's own Nightscout records (entries,
    /// treatments, profile): the same format `sim-server generate` writes.
    Dataset(DatasetArgs),
    /// Identify a virtual twin of the person from a records dataset: the nearest population
    /// patients given the person's weight and therapy, eleven model factors fitted to the
    /// recorded CGM, an ensemble of plausible twins; writes DIR/twin.json and report.md, a
    /// patient for every command as `--patient twin:DIR` (or `twin:DIR@K`, member K).
    Twin(TwinArgs),
    /// Validate twins where the truth is known: simulated patients' records exported as a
    /// Nightscout upload, twins identified without the patient in the population, policies
    /// in closed loop on truth and twin; writes OUT/check.md and check.json.
    TwinCheck(TwinCheckArgs),
    /// How strongly λ acts on checkpoints' critics over a dataset's states: mean Q₁ and
    /// |Q₁| at the policy's actions (SPEC's normaliser), the offset-free mean |Q₁ − mean Q₁|,
    /// the slope mean |∂Q₁/∂a| and the push slope / mean |Q₁|
    /// (docs/decisions/0029-the-tunings-critics.md).
    CriticScale {
        /// Dataset folder (`trainer dataset` or `sim-server generate`).
        #[arg(long)]
        data: PathBuf,
        /// Patient in the dataset.
        #[arg(long)]
        patient: String,
        /// Checkpoint folders with critics (π_priori's, or tuned policies').
        #[arg(required = true)]
        checkpoints: Vec<PathBuf>,
    },
    /// Judge policies offline on the last stretch of a dataset (no simulator needed):
    /// fitted-Q 10-day returns, the recorded doses' own return, doses and the departure
    /// from π_priori.
    JudgeOffline {
        /// Dataset folder (`trainer dataset` or `sim-server generate`).
        #[arg(long)]
        data: PathBuf,
        /// Patient in the dataset.
        #[arg(long)]
        patient: String,
        /// Policies: data (the recorded doses), basal, checkpoint:DIR (repeat or comma-separate).
        #[arg(long, value_delimiter = ',', required = true)]
        policy: Vec<String>,
        /// π_priori's checkpoint (for the departure column).
        #[arg(long)]
        prior: Option<PathBuf>,
        /// The reward judged: magni, or a reward model's folder (`model:DIR`, e.g. trained on
        /// sketched labels).
        #[arg(long, default_value = "magni")]
        reward: String,
        /// Fraction of the rows held out at the end (whole episodes).
        #[arg(long, default_value_t = 0.25)]
        holdout: f64,
        /// Passes of the fitted Q over the held-out rows.
        #[arg(long, default_value_t = 100)]
        epochs: usize,
        /// Discount of the fitted Q.
        #[arg(long, default_value_t = 0.99)]
        gamma: f64,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Launch sim-server and controller, record their run, and summarise it.
    Collect {
        /// Run config (TOML); default: a small demonstrator dataset (3 median patients, 10 days).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder.
        #[arg(long, default_value = "data/collect")]
        out: PathBuf,
        /// Replace a dataset already in --out.
        #[arg(long)]
        force: bool,
        /// Policy for the controller: pid, basal or checkpoint:DIR.
        #[arg(long, default_value = "pid")]
        policy: String,
    },
}

/// Arguments every training command takes.
#[derive(clap::Args)]
pub struct Common {
    /// Dataset folder (from `sim-server generate` or `trainer record`).
    #[arg(long)]
    pub data: PathBuf,
    /// Patient in the dataset.
    #[arg(long)]
    pub patient: String,
    /// Epoch budget.
    #[arg(long, value_enum, default_value = "quick")]
    pub profile: Profile,
    /// Training config (TOML); overrides --profile.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Training seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// `trainer pipeline`'s arguments.
#[derive(clap::Args)]
pub struct PipelineArgs {
    /// Dataset folder; default: generate the demonstrator's data for --patient.
    #[arg(long, conflicts_with = "nightscout")]
    pub data: Option<PathBuf>,
    /// A patient's own records instead of a simulator's: the Nightscout entries export
    /// (`/api/v1/entries.json`); needs --treatments, --nightscout-profile, --weight-kg and
    /// a sketched --labels file. The policies are judged offline on the records' last
    /// stretch (--holdout), which no stage learns from.
    #[arg(long, requires_all = ["treatments", "nightscout_profile", "weight_kg"])]
    pub nightscout: Option<PathBuf>,
    /// With --nightscout: the treatments export (`/api/v1/treatments.json`).
    #[arg(long, requires = "nightscout")]
    pub treatments: Option<PathBuf>,
    /// With --nightscout: the profile export (`/api/v1/profile.json`).
    #[arg(long, requires = "nightscout")]
    pub nightscout_profile: Option<PathBuf>,
    /// With --nightscout: body weight, kg.
    #[arg(long, requires = "nightscout")]
    pub weight_kg: Option<f64>,
    /// With --nightscout: the pump's maximum basal, U/h (default: Loop's loopSettings).
    #[arg(long, requires = "nightscout")]
    pub max_basal: Option<f64>,
    /// With --nightscout: units of the entries' `sgv`.
    #[arg(long, value_enum, default_value_t = Units::Auto)]
    pub units: Units,
    /// With --nightscout: fraction of the rows (whole episodes from the end) judged on.
    #[arg(long, default_value_t = 0.25)]
    pub holdout: f64,
    /// With --nightscout: passes of the offline judge's fitted Q over the judged rows.
    #[arg(long, default_value_t = 100)]
    pub judge_epochs: usize,
    /// With --nightscout: the offline judge's discount (its fitted Q runs at least
    /// 5/((1 − γ)·τ) updates per policy, τ = 0.05: 10,000 at 0.99).
    #[arg(long, default_value_t = 0.99)]
    pub judge_gamma: f64,
    /// With --nightscout, for a simulated patient's export (`sim-server export-nightscout`,
    /// --patient naming it): also run every judged policy in closed loop on that patient
    /// (--sim-preset, --episodes, --days), the truth the offline judge is checked against.
    #[arg(long, requires = "nightscout")]
    pub check_in_simulator: bool,
    /// With --nightscout: also identify a virtual twin from the records (`trainer twin`)
    /// and judge every learnt policy in closed loop on each of its members (--episodes,
    /// --days); a policy unsafe on any plausible twin is marked not to be dosed.
    #[arg(long, requires = "nightscout")]
    pub twin: bool,
    /// Members of the twin's ensemble.
    #[arg(long, default_value_t = 8)]
    pub twin_members: usize,
    /// Nelder–Mead iterations of the twin's fit.
    #[arg(long, default_value_t = 250)]
    pub twin_iterations: u64,
    /// Transitions to collect without --data.
    #[arg(long, default_value_t = 100_000)]
    pub samples: u64,
    /// Without --data: generate in this process instead of through the three processes.
    #[arg(long)]
    pub in_process: bool,
    /// Patient [default: adult#003; with --nightscout, the name the rows carry: me].
    #[arg(long)]
    pub patient: Option<String>,
    /// Simulation preset of the generated data without --data: paper (the default: the
    /// demonstrator the paper's numbers came from) or spec (SPEC §1–2's bolus calculator);
    /// with --check-in-simulator, the simulated patient's (default spec).
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(sim_server::config::PRESETS))]
    pub sim_preset: Option<String>,
    /// Epoch budget.
    #[arg(long, value_enum, default_value = "quick")]
    pub profile: Profile,
    /// Preference (simulated feedback): a BG target moves the policy visibly along λ.
    #[arg(long, default_value = "target120")]
    pub preference: Preference,
    /// Labels: a number of simulated labels (--preference), or a labels file (the sketch
    /// page's, or `trainer label`'s) the reward model learns from instead.
    #[arg(long, default_value_t = LabelsArg::Count(DEFAULT_LABEL_COUNT))]
    pub labels: LabelsArg,
    /// Fraction of labels negated.
    #[arg(long, default_value_t = 0.0)]
    pub negated: f64,
    /// Label noise in units of the labels' SD.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// λ values (comma-separated) evaluated beside the λ-curve; with the slider each is a
    /// point of the one tuned actor, 0…5.
    #[arg(long, value_delimiter = ',', default_value = "2.5")]
    pub lambda: Vec<Lambda>,
    /// Training seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Evaluation episodes.
    #[arg(long, default_value_t = 5)]
    pub episodes: u32,
    /// Days per evaluation episode.
    #[arg(long, default_value_t = 10)]
    pub days: u32,
    /// Training config (TOML: profile, td3bc, prior_epochs, tune_epochs, reward_model); overrides --profile.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Reuse this π_priori checkpoint (trained on the same --data) instead of training one.
    #[arg(long)]
    pub prior: Option<PathBuf>,
    /// Points of the slider's λ-curve (its safe range is found on them).
    #[arg(long, default_value_t = 21)]
    pub curve_points: usize,
    /// Output folder.
    #[arg(long, default_value = "runs/pipeline")]
    pub out: PathBuf,
}

/// `--labels`: a count of simulated labels, or a labels file.
#[derive(Debug, Clone, PartialEq)]
pub enum LabelsArg {
    /// Simulated labels of the preference.
    Count(usize),
    /// A labels file.
    File(PathBuf),
}

impl std::str::FromStr for LabelsArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.is_empty() {
            return Err("empty: give a number of simulated labels or a labels file".into());
        }
        if s.bytes().all(|b| b.is_ascii_digit()) {
            return s.parse().map(Self::Count).map_err(|e| format!("'{s}': {e}"));
        }
        Ok(Self::File(PathBuf::from(s)))
    }
}

impl std::fmt::Display for LabelsArg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Count(n) => write!(f, "{n}"),
            Self::File(p) => write!(f, "{}", p.display()),
        }
    }
}

/// `trainer sketch`'s arguments.
#[derive(clap::Args)]
pub struct SketchArgs {
    /// Dataset folder to label (default: the demo, three weeks of a simulated patient).
    #[arg(long, conflicts_with = "nightscout")]
    pub data: Option<PathBuf>,
    /// A Nightscout entries export (JSON: `sgv`, `date`) to label.
    #[arg(long)]
    pub nightscout: Option<PathBuf>,
    /// The Nightscout treatments export (JSON: insulin, carbs, temp basals).
    #[arg(long, requires = "nightscout")]
    pub treatments: Option<PathBuf>,
    /// Units of the entries' `sgv`.
    #[arg(long, value_enum, default_value_t = Units::Auto)]
    pub units: Units,
    /// Patient: one of --data's (default: its only one), or the name for --nightscout records
    /// (default: me, as `trainer dataset` names them, so the labels join its rows).
    #[arg(long)]
    pub patient: Option<String>,
    /// Labels file, read back if it exists and saved as you draw [default: sketch-labels.csv;
    /// the demo's: DEMO_DIR/labels.csv].
    #[arg(long)]
    pub labels: Option<PathBuf>,
    /// A checkpoint (π_priori or tuned, of this patient) whose suggested basal is drawn
    /// beside the delivered one; needs --data (the state features are the dataset's).
    #[arg(long, requires = "data")]
    pub checkpoint: Option<PathBuf>,
    /// Folder the demo's dataset is generated into.
    #[arg(long, default_value = "sketch-demo")]
    pub demo_dir: PathBuf,
    /// The run config of a running `controller serve` whose slider the page's λ control
    /// moves (`controller set-lambda` from the page); its range is --checkpoint's safe
    /// range when that is a slider policy, else 0 (only π_priori).
    #[arg(long)]
    pub controller_config: Option<PathBuf>,
    /// Port (0 picks a free one).
    #[arg(long, default_value_t = 8787)]
    pub port: u16,
    /// Address to listen on; the default keeps the page on this machine.
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: std::net::IpAddr,
}

/// `trainer dataset`'s arguments.
#[derive(clap::Args)]
pub struct DatasetArgs {
    /// The Nightscout entries export (`/api/v1/entries.json`).
    #[arg(long)]
    pub nightscout: PathBuf,
    /// The treatments export (`/api/v1/treatments.json`): temp basals, boluses, carbs,
    /// suspends, profile switches.
    #[arg(long)]
    pub treatments: PathBuf,
    /// The profile export (`/api/v1/profile.json`): basal schedule, time zone.
    #[arg(long)]
    pub profile: PathBuf,
    /// Body weight, kg (a state feature; Nightscout holds none).
    #[arg(long)]
    pub weight_kg: f64,
    /// The pump's maximum basal, U/h (default: Loop's loopSettings in the profile).
    #[arg(long)]
    pub max_basal: Option<f64>,
    /// Units of the entries' `sgv`.
    #[arg(long, value_enum, default_value_t = Units::Auto)]
    pub units: Units,
    /// The name the rows carry.
    #[arg(long, default_value = "me")]
    pub patient: String,
    /// Shortest stretch between gaps kept as an episode, in 3-minute steps (default: 2 h).
    #[arg(long, default_value_t = trainer::data::own_records::DEFAULT_MIN_EPISODE_STEPS)]
    pub min_episode_steps: usize,
    /// Output folder (created owner-only).
    #[arg(long)]
    pub out: PathBuf,
}

/// `trainer twin`.
#[derive(Debug, clap::Args)]
pub struct TwinArgs {
    /// Dataset folder (`trainer dataset --nightscout …`; a `sim-server generate` one works too).
    #[arg(long)]
    pub data: PathBuf,
    /// Patient in the dataset.
    #[arg(long)]
    pub patient: String,
    /// Output folder: the twin.
    #[arg(long)]
    pub out: PathBuf,
    /// Members of the ensemble (1: the all-days fit only).
    #[arg(long, default_value_t = 8)]
    pub members: usize,
    /// Fraction of the days (the last ones) held out to measure the fit.
    #[arg(long, default_value_t = 0.2)]
    pub holdout: f64,
    /// Population patients tried as bases, nearest first.
    #[arg(long, default_value_t = 3)]
    pub bases: usize,
    /// Population patients never used as bases, comma-separated (a validation leaves out
    /// the patient the records came from).
    #[arg(long, value_delimiter = ',')]
    pub exclude: Vec<String>,
    /// Carb ratio, g/U (default: the profile's, from the dataset).
    #[arg(long)]
    pub carb_ratio: Option<f64>,
    /// Correction factor, mg/dL per U (default: the profile's, from the dataset).
    #[arg(long)]
    pub isf: Option<f64>,
    /// Nelder–Mead iterations of the all-days fit (bootstrap members get half).
    #[arg(long, default_value_t = 250)]
    pub iterations: u64,
    /// Seed of the bootstrap draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// What the fit minimises: the error in mg/dL, or on Kovatchev's risk-symmetrised
    /// scale (lows weigh as their risk does).
    #[arg(long, value_enum, default_value = "risk")]
    pub loss: trainer::twin::Loss,
}

/// `trainer twin-check`.
#[derive(Debug, clap::Args)]
pub struct TwinCheckArgs {
    /// True patients, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "adolescent#006,adult#003,child#004")]
    pub patients: Vec<String>,
    /// Days of records, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "30,90")]
    pub days: Vec<u32>,
    /// PID targets of the policies compared (beside the scheduled basal), mg/dL.
    #[arg(long, value_delimiter = ',', default_value = "80,100,120,140,160,180")]
    pub pid_targets: Vec<f64>,
    /// Multiples of the scheduled basal compared (at every step), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0.5,1.5,2,3")]
    pub basal_multiples: Vec<f64>,
    /// Evaluation episodes per policy.
    #[arg(long, default_value_t = 5)]
    pub episodes: u32,
    /// Days per evaluation episode.
    #[arg(long, default_value_t = 10)]
    pub episode_days: u32,
    /// Twin members.
    #[arg(long, default_value_t = 8)]
    pub members: usize,
    /// Seed of the records.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The true patients' world (a simulator config TOML: their meals, sensor, bolus
    /// calculator), for their records and their closed loop; default SPEC's.
    #[arg(long)]
    pub sim_config: Option<PathBuf>,
    /// What the twins eat in closed loop: `same` (the truth's scenario and draws: the
    /// physiology alone is judged), `recorded` (the records' days, as on a person's
    /// records, where the truth's scenario is unknown) or `population` (SPEC's random
    /// meals, whatever the truth eats).
    #[arg(long, value_enum, default_value_t = trainer::twin::check::TwinMeals::Same)]
    pub twin_meals: trainer::twin::check::TwinMeals,
    /// Working folder (records, datasets, twins: a person's data, keep it out of git).
    #[arg(long)]
    pub work: PathBuf,
    /// Output folder of the table.
    #[arg(long)]
    pub out: PathBuf,
}
