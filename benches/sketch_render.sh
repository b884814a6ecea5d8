#!/usr/bin/env bash
# How fast the sketch page loads and draws a long history: `trainer sketch` on a dataset of
# N samples (default 100,000 = 208 days of adult#003), headless Chromium via chromedriver;
# prints the page's load time (fetch + parse of the history) and the mean time to draw all
# four panels for a day, a week and the whole history.
#
#   benches/sketch_render.sh [SAMPLES]
set -euo pipefail
cd "$(dirname "$0")/.."
samples="${1:-100000}"
cargo build --release -q --workspace
bin="${CARGO_TARGET_DIR:-target}/release"
work="$(mktemp -d "${TMPDIR:-/tmp}/paint-rs-sketch-bench.XXXXXX")"
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
"$bin/sim-server" generate --patients adult#003 --samples "$samples" --out "$work/data" >/dev/null 2>&1
"$bin/trainer" sketch --data "$work/data" --labels "$work/labels.csv" --port 0 > "$work/sketch.out" &
for _ in $(seq 100); do grep -q http "$work/sketch.out" 2>/dev/null && break; sleep 0.1; done
url="$(grep -o 'http://[^ ]*' "$work/sketch.out" | head -n 1)"
python3 benches/scripts/sketch_render.py "$url" "$work/profile"
