//! benches: comparison scripts and benchmarks, each against its baseline in the same run.
//!
//! - `cargo bench -p benches` (`benches/hot_paths.rs`): criterion benches of the hot paths,
//!   seeded, set-up outside the timing: one simulated minute of a patient, one cohort tick
//!   of the 30 patients, one TD3+BC update (the set-up `trainer bench-td3` uses), one
//!   dataset row written, one observation → dose round trip over iceoryx2.
//! - `benches/sim_throughput.sh`: the simulator's exact integrator against simglucose
//!   0.2.11 itself (installed from PyPI into a throwaway virtualenv), and the 2-thread
//!   scaling of a 30-patient cohort.
//! - `benches/scripts/make_golden.py`: writes the extra golden trajectories of the
//!   fidelity tests with simglucose.
//! - `benches/scripts/metrics_fixture.py`: the iglu-python fixture of the metrics test.
//! - `src/fuzz.rs`: the fuzz targets of every parser of outside input (`cargo test -p
//!   benches --test fuzz` in CI, `benches/fuzz.sh` for a long campaign).

pub mod fuzz;
