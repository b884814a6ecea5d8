#!/usr/bin/env bash
# Transitions per second through the three processes (sim-server serve + controller serve
# + trainer record, via `trainer collect`) against the in-process cohort engine
# (`sim-server generate`: the same cohort, PID demonstrator and CSV dataset, in one
# process) for 1, 64 and 1,024 patients, in alternating rounds; and the observation -> dose
# round trip p50/p99 for 1 and 64 patients, spinning first (run.spin_us = 200) and blocking
# only. Arguments go to benches/scripts/ipc_throughput.py (--rounds R, --dir DIR,
# --sizes N:TICKS,...).
#
#   benches/ipc_throughput.sh [--rounds 5]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q --workspace
exec python3 benches/scripts/ipc_throughput.py "${CARGO_TARGET_DIR:-target}/release" "$@"
