//! trainer: records transitions from the simulator service into datasets, and drives
//! whole collection runs over the three processes. Reward learning, TD3+BC, π_priori,
//! tuning, evaluation and sweeps are not built yet (learning and sweep issues).

pub mod collect;
pub mod record;
