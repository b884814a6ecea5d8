#!/usr/bin/env bash
# A long fuzz campaign over every parser of outside input (benches/src/fuzz.rs):
#   benches/fuzz.sh [CASES_PER_TARGET] [SEED]      (default 100000 cases, seed 1)
# Prints one CSV row per target (cases, parsed, refused, failures, slowest case, wall time);
# failing inputs are written to the temp folder and the script exits 1.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-${TMPDIR:-/tmp}/paint-rs-target}"
cargo build --release -q -p benches --bin fuzz
exec nice -n 10 "$CARGO_TARGET_DIR/release/fuzz" --cases "${1:-100000}" --seed "${2:-1}"
