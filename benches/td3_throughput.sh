#!/usr/bin/env bash
# TD3+BC updates per second: trainer's burn implementation against PyTorch, same update,
# same networks (the paper's: actor and twin critics 2 x 256), batch 256, same thread
# count, in one run on this machine. Prints both and the ratio.
#
#   benches/td3_throughput.sh                 # 2,000 timed updates after 200 warm-up, 1 thread
#   THREADS=2 UPDATES=4000 benches/td3_throughput.sh
#   TORCH_VENV=/path/to/venv ...              # reuse a virtualenv with torch
#
# PyTorch is installed from PyPI into a throwaway virtualenv under the temp folder
# (about 2.8 GB download: PyPI's torch wheel carries CUDA libraries).
set -euo pipefail
cd "$(dirname "$0")/.."
THREADS="${THREADS:-1}"
UPDATES="${UPDATES:-2000}"
WARMUP="${WARMUP:-200}"
venv="${TORCH_VENV:-${TMPDIR:-/tmp}/paint-rs-torch-venv}"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import torch" 2>/dev/null; then
  echo "installing torch into $venv ..." >&2
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q torch numpy
fi
cargo build --release -q -p trainer
bin="${CARGO_TARGET_DIR:-target}/release/trainer"
echo "== burn 0.22 (flex), trainer bench-td3, $THREADS thread(s)"
rs=$(RAYON_NUM_THREADS="$THREADS" "$bin" bench-td3 --updates "$UPDATES" --warmup "$WARMUP" --threads "$THREADS" | tail -n 1)
echo "$rs"
echo "== PyTorch, $THREADS thread(s)"
py=$("$venv/bin/python" benches/scripts/td3_torch.py "$UPDATES" "$WARMUP" "$THREADS" | tail -n 1)
echo "$py"
python3 - "$rs" "$py" <<'PY'
import json, sys
rs, py = (json.loads(a) for a in sys.argv[1:])
print(f"burn {rs['updates_per_s']:.0f} updates/s vs PyTorch {py['version']} {py['updates_per_s']:.0f} updates/s "
      f"-> {rs['updates_per_s'] / py['updates_per_s']:.2f}x ({rs['threads']} thread(s))")
PY
