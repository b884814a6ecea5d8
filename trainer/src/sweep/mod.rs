//! Scripted sweeps (`trainer sweep`, `trainer trial`, `trainer sweep-report`): a sweep
//! file's grid expands into trials (`grid`); each trial runs its stages on data, π_priori
//! and reward models cached under the sweep folder (`trial`, `cache`) and appends one row
//! to `results.jsonl` (`results`); trials run on a local process pool or a Slurm array
//! (`pool`), trials that differ only in λ as one job whose tunings train as an ensemble;
//! the report merges the rows into `trials.csv`, Markdown tables beside the
//! paper's numbers (`tables`, `paper`) and PNG figures (`figures`, `plots`); a campaign
//! (`campaign`) runs several sweeps in chains and keeps their committed rows in step.

pub mod cache;
pub mod campaign;
pub mod curve;
pub mod figures;
pub mod grid;
pub mod job;
pub mod lambda_curve;
pub mod paper;
pub mod pid_search;
pub mod plots;
pub mod pool;
pub mod report;
pub mod results;
pub mod slider_tables;
pub mod tables;
pub mod trial;

#[cfg(test)]
mod tests;

pub use grid::{SweepFile, SweepFileError};
pub use job::{run_job, run_trial};
pub use pool::{emit_slurm, run_local};
pub use report::report;
pub use results::{read_results, ResultRow, RESULTS_FILE};
pub use trial::{group_jobs, job_key, Arm, PaintArm, Trial};
