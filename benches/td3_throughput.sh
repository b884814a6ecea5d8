#!/usr/bin/env bash
# TD3+BC updates per second: the trainer's hand-written update ("fast", what training runs)
# and burn's autodiff reference against PyTorch — same update, same networks (the paper's:
# actor and twin critics 2 x 256), batch 256 — on 1 and on 2 threads, in one run on this
# machine. Our two time the real training loop (batches sampled from a replay of real
# demonstrator data, target noise, the anchor, the loss bookkeeping); PyTorch cycles 16
# prepared batches, which flatters it a little. This machine's speed drifts, so the
# set-ups take turns over ROUNDS rounds and each figure is the median of its rounds.
#
#   benches/td3_throughput.sh                  # 3 rounds of 1,500 timed updates after 150 warm-up
#   ROUNDS=5 UPDATES=3000 benches/td3_throughput.sh
#   TORCH_VENV=/path/to/venv ...               # reuse a virtualenv with torch
#
# PyTorch is installed from PyPI into a throwaway virtualenv under the temp folder
# (about 2.8 GB download: PyPI's torch wheel carries CUDA libraries).
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS="${ROUNDS:-3}"
UPDATES="${UPDATES:-1500}"
WARMUP="${WARMUP:-150}"
venv="${TORCH_VENV:-${TMPDIR:-/tmp}/paint-rs-torch-venv}"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import torch" 2>/dev/null; then
  echo "installing torch into $venv ..." >&2
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q torch numpy
fi
cargo build --release -q --bin trainer  # --bin: features resolved over the workspace, as `cargo build --release` does
bin="${CARGO_TARGET_DIR:-target}/release/trainer"
out="$(mktemp)"
trap 'rm -f "$out"' EXIT
for round in $(seq "$ROUNDS"); do
  for threads in 1 2; do
    for engine in fast burn; do
      RAYON_NUM_THREADS="$threads" "$bin" bench-td3 --engine "$engine" --updates "$UPDATES" --warmup "$WARMUP" \
        --threads "$threads" 2>/dev/null | tail -n 1 >>"$out"
    done
    "$venv/bin/python" benches/scripts/td3_torch.py "$UPDATES" "$WARMUP" "$threads" | tail -n 1 >>"$out"
  done
  echo "round $round of $ROUNDS done" >&2
done
python3 - "$out" <<'PY'
import json, statistics, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
med = {}
for r in rows:
    med.setdefault((r["impl"], r["threads"]), []).append(r["updates_per_s"])
med = {k: statistics.median(v) for k, v in med.items()}
torch_version = next(r["version"] for r in rows if r["impl"] == "pytorch")
print(f"TD3+BC updates/s, median of {len(rows) // 6} rounds (PyTorch {torch_version}):")
print(f"{'':>22} {'1 thread':>10} {'2 threads':>10} {'2t / 1t':>8}")
for impl in ["fast", "burn", "pytorch"]:
    a, b = med[(impl, 1)], med[(impl, 2)]
    print(f"{impl:>22} {a:10.0f} {b:10.0f} {b / a:8.2f}")
for impl in ["fast", "burn"]:
    print(f"{impl} / PyTorch: {med[(impl, 1)] / med[('pytorch', 1)]:.2f}x on 1 thread, "
          f"{med[(impl, 2)] / med[('pytorch', 2)]:.2f}x on 2 threads")
PY
