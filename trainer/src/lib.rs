//! trainer: records transitions from the simulator service into datasets, drives whole
//! collection runs over the three processes, and learns PAINT's policies: dataset loading,
//! normalisation, n-step targets, simulated preference labels, the reward model, TD3+BC
//! (π_priori and the λ-constrained tuning), checkpoints and the closed-loop evaluation.

pub mod collect;
pub mod dataset;
pub mod evaluate;
pub mod labelling;
pub mod labels_file;
pub mod nets;
pub mod nightscout;
pub mod normalization;
pub mod nstep;
pub mod pipeline;
pub mod plots;
pub mod preferences;
pub mod record;
pub mod reward_model;
pub mod sketch;
pub mod stratified;
pub mod sweep;
pub mod td3bc;
pub mod train;
