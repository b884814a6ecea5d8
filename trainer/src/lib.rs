//! trainer: dataset recording and loading, preference functions, reward model, TD3+BC with
//! n-step returns, π_priori, safety-constrained tuning, evaluation and sweeps.
//!
//! Not built yet: it arrives with the learning and sweep issues. Datasets to learn from are
//! written today by `sim-server generate` (format in README.md).
