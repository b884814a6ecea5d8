//! trainer: records transitions from the simulator service into datasets, drives whole
//! collection runs over the three processes, and holds the data side of learning:
//! dataset loading, normalisation, n-step targets and stratified sampling. The reward
//! model, TD3+BC, π_priori, tuning, evaluation and sweeps are not built yet.

pub mod collect;
pub mod dataset;
pub mod labelling;
pub mod labels_file;
pub mod normalization;
pub mod nstep;
pub mod preferences;
pub mod record;
pub mod stratified;
