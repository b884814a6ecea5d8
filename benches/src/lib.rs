//! benches: comparison scripts and benchmarks, each against its baseline in the same run.
//!
//! - `benches/sim_throughput.sh`: the simulator's exact integrator against simglucose
//!   0.2.11 itself (installed from PyPI into a throwaway virtualenv), and the 2-thread
//!   scaling of a 30-patient cohort.
//! - `benches/scripts/make_golden.py`: writes the extra golden trajectories of the
//!   fidelity tests with simglucose.
//! - `benches/scripts/metrics_fixture.py`: the iglu-python fixture of the metrics test.
