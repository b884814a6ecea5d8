//! controller: the `Policy` trait and its policies (PID demonstrator, fixed basal, trained
//! TD3+BC actor from a checkpoint) with the safety limits on every dose, and the
//! controller service.
//!
//! Not built yet: the service and the trained policy arrive with the IPC and learning
//! issues. The in-process controller interface and the PID demonstrator live in
//! `sim-server` (`sim_server::controller`, `sim_server::demonstrator`) so the cohort engine
//! can call them without IPC; this crate will wrap them.
