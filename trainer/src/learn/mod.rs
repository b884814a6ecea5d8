//! Learning PAINT's policies (SPEC §4–5): the networks' inputs and their normalisation,
//! the networks, n-step targets, the replay, TD3+BC (π_priori and the λ-constrained
//! tuning), the reward model with its stratified batches, checkpoint I/O, the training
//! config and the stages that tie them together.

pub mod bench;
pub mod checkpoint_io;
pub mod config;
pub mod fast;
pub mod inputs;
pub mod nets;
pub mod nstep;
pub mod progress;
pub mod replay;
pub mod resume;
pub mod reward_model;
pub mod stages;
pub mod stratified;
pub mod td3bc;

pub use config::{Lambda, Profile, TrainConfig};
pub use reward_model::RewardModel;
pub use stages::{train_prior, train_reward, tune, StageSummary, PRIOR_ALPHA};
