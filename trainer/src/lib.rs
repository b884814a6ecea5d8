//! trainer: PAINT's loop for one patient's records, in data-flow order —
//! `data` (datasets, the recorder and three-process collection, Nightscout imports) →
//! `labels` (preferences, simulated labelling, the labels file) → `learn` (inputs, nets,
//! TD3+BC for π_priori and the λ-constrained tuning, the reward model, checkpoints) →
//! `evaluate` (closed loop against the PID benchmark) → `pipeline` (the chain as named
//! stages) and `sweep` (grids of trials and the paper's tables). `sketch` is a separate
//! front end: the page where a patient draws reward labels; `twin` identifies a person's
//! virtual patient from their records, so policies learnt from them are judged in closed loop.

pub mod data;
pub mod evaluate;
pub mod labels;
pub mod learn;
pub mod pipeline;
pub mod sketch;
pub mod sweep;
pub mod twin;
