#!/usr/bin/env bash
# Steps per second through gymnasium's API: PAINT-rs's env and 30-patient vector env
# against simglucose 0.2.11's gymnasium env, in the same run (issue 41, item 4). Each side
# in its own virtualenv (simglucose pins gymnasium 0.29; ours needs 1.x), both under the
# target directory (simglucose 0.2.11 needs a scipy before 1.14: later ones refuse its
# ODE function). Prints the three JSON lines and both ratios.
#   benches/gym_speed.sh [STEPS_SIMGLUCOSE] [STEPS_PAINT]
set -euo pipefail
cd "$(dirname "$0")/.."
T=${CARGO_TARGET_DIR:-${TMPDIR:-/tmp}/paint-rs-target}
ours=$T/paint-py-venv sim=$T/simglucose-venv
[ -x "$ours/bin/maturin" ] || { python3 -m venv "$ours" && "$ours/bin/pip" install -q maturin==1.7.4 gymnasium==1.2.2 numpy==2.2.6 pytest==8.3.5; }
[ -x "$sim/bin/python" ] || { python3 -m venv "$sim" && "$sim/bin/pip" install -q simglucose==0.2.11 "scipy==1.13.1" "numpy<2"; }
(cd python && VIRTUAL_ENV=$ours CARGO_TARGET_DIR=$T/paint-py-build "$ours/bin/maturin" develop --release --quiet)
s=$("$sim/bin/python" benches/scripts/gym_speed.py simglucose "${1:-2000}")
e=$("$ours/bin/python" benches/scripts/gym_speed.py paint-env "${2:-200000}")
v=$("$ours/bin/python" benches/scripts/gym_speed.py paint-vector "$(( ${2:-200000} / 30 ))")
printf '%s\n%s\n%s\n' "$s" "$e" "$v"
python3 - "$s" "$e" "$v" <<'PY'
import json, sys
s, e, v = (json.loads(x)["patient_steps_per_s"] for x in sys.argv[1:])
print(f"one env: {e:,.0f} steps/s against simglucose's {s:,.1f}: {e / s:,.0f}x")
print(f"30-patient vector env: {v:,.0f} patient-steps/s: {v / s:,.0f}x")
PY
