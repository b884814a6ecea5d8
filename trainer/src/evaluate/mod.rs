//! Closed-loop evaluation (SPEC §7): the policies under test run the simulator on an
//! evaluation seed; episode results, per-policy summaries, the case-study metrics and the
//! evaluation's CSV and Markdown files; and, where no simulator of the person exists, the
//! offline judge (`offline.rs`: fitted-Q evaluation on a later stretch of the records).

pub mod case;
pub mod closed_loop;
pub mod critics;
pub mod departure;
pub mod direction;
pub mod offline;
pub mod pid_table;
pub mod report;
pub mod summary;

pub use case::{CaseMetrics, EventProfile};
pub use closed_loop::{evaluate, evaluation_seed, EvalPolicy, EVAL_SEED_OFFSET};
pub use report::{markdown, write_report};
pub use summary::{median, summarize, EpisodeMetrics, EpisodeResult, PolicySummary};
