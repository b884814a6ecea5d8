#!/usr/bin/env bash
# Simulator throughput: sim-server's exact integrator against simglucose 0.2.11 itself,
# on this machine, in one go, with the same thread count (1) and the same patients; then
# the 2-thread scaling of a 30-patient cohort. Prints each figure and the ratios.
#
#   benches/sim_throughput.sh            # simglucose 1 day x 3 patients, Rust 10 days
#   SIMGLUCOSE_VENV=/path/to/venv ...    # reuse a virtualenv that has simglucose==0.2.11
#
# simglucose is installed from PyPI into a throwaway virtualenv under the temp folder.
set -euo pipefail
cd "$(dirname "$0")/.."
PATIENTS="adolescent#006 adult#003 child#004"
SG_DAYS="${SG_DAYS:-1}"
RS_DAYS="${RS_DAYS:-20}"

venv="${SIMGLUCOSE_VENV:-${TMPDIR:-/tmp}/paint-rs-simglucose-venv}"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import simglucose" 2>/dev/null; then
  echo "installing simglucose==0.2.11 into $venv ..." >&2
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q simglucose==0.2.11
fi
cargo build --release -q -p sim-server
bin="${CARGO_TARGET_DIR:-target}/release/sim-server"

echo "== simglucose 0.2.11, 1 process, $SG_DAYS day(s) x 3 patients (closed loop: CGM, pump, meals, BB controller)"
sg_out=$("$venv/bin/python" benches/scripts/simglucose_speed.py "$SG_DAYS" $PATIENTS 2>/dev/null)
echo "$sg_out"
sg_bare=$(echo "$sg_out" | grep "bare model")
sg=$(echo "$sg_out" | grep "closed loop")
echo "== sim-server, exact integrator, 1 thread, $RS_DAYS days x the same 3 patients (closed loop: CGM, pump, meals, boluses, PID)"
rs=$("$bin" bench --patients "$(echo $PATIENTS | tr ' ' ,)" --days "$RS_DAYS" --threads 1 2>/dev/null | tail -n 1)
echo "$rs"
echo "== sim-server, 30 patients x $RS_DAYS days, 1 and 2 threads"
one=$("$bin" bench --patients all --days "$RS_DAYS" --threads 1 2>/dev/null | tail -n 1)
two=$("$bin" bench --patients all --days "$RS_DAYS" --threads 2 2>/dev/null | tail -n 1)
echo "$one"
echo "$two"
python3 - "$sg_bare" "$sg" "$rs" "$one" "$two" <<'PY'
import json, sys
bare, sg, rs, one, two = (json.loads(a) for a in sys.argv[1:])
r = rs['patient_minutes_per_s']
print(f"exact integrator, closed loop, 1 thread vs simglucose closed loop, same patients: "
      f"{r:.0f} / {sg['patient_minutes_per_s']:.1f} = {r / sg['patient_minutes_per_s']:.0f}x")
print(f"exact integrator, closed loop, 1 thread vs simglucose's bare T1DPatient.step (its fastest path): "
      f"{r:.0f} / {bare['patient_minutes_per_s']:.1f} = {r / bare['patient_minutes_per_s']:.0f}x")
print(f"2 threads vs 1 thread, 30 patients: {two['patient_minutes_per_s']:.0f} / "
      f"{one['patient_minutes_per_s']:.0f} = {two['patient_minutes_per_s'] / one['patient_minutes_per_s']:.2f}x")
PY
