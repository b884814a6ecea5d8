#!/usr/bin/env bash
# Transitions per second through the three processes (sim-server serve + controller serve
# + trainer record, via `trainer collect`) against the in-process cohort engine
# (`sim-server generate`: the same cohort, PID demonstrator and CSV dataset, in one
# process) for 1, 64 and 1,024 patients, in one go; and the observation -> dose round
# trip p50/p99 for 1 and 64 patients, spinning first (run.spin_us = 200) and blocking only.
#
#   benches/ipc_throughput.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q --workspace
bin="${CARGO_TARGET_DIR:-target}/release"
work="$(mktemp -d "${TMPDIR:-/tmp}/paint-rs-ipc-bench.XXXXXX")"
trap 'rm -rf "$work"' EXIT

run_ipc() { # patients ticks spin_us name
  cat > "$work/$4.toml" <<TOML
[run]
name = "bench-$$-$4"
patients = "adult#003"
copies = $1
ticks = $2
spin_us = $3
flush_every_ticks = 1000
TOML
  "$bin/trainer" collect --config "$work/$4.toml" --out "$work/$4" --force 2>/dev/null | tail -n 1
}

printf "%-9s %-7s %13s %13s %7s %13s %7s %11s %11s\n" patients ticks "in-process/s" "3-proc wall/s" ratio "3-proc loop/s" ratio "rtt p50 us" "rtt p99 us"
for spec in "1 20000" "64 2000" "1024 600"; do
  set -- $spec
  n=$1; ticks=$2
  inproc=$("$bin/sim-server" generate --patients adult#003 --copies "$n" --samples "$ticks" --out "$work/inproc-$n" --force | tail -n 1)
  ipc=$(run_ipc "$n" "$ticks" 200 "ipc-$n")
  python3 - "$n" "$ticks" "$inproc" "$ipc" <<'PY'
import json, re, sys
n, ticks, inproc, ipc = sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4])
m = re.search(r"wrote (\d+) transitions in ([0-9.]+) s", inproc)
base = int(m.group(1)) / float(m.group(2))
sim = ipc["simulator"]
wall, loop = ipc['transitions_per_s'], sim['transitions_per_s']
print(f"{n:<9} {ticks:<7} {base:13.0f} {wall:13.0f} {wall / base:7.2f} {loop:13.0f} {loop / base:7.2f} "
      f"{sim['round_trip_p50_us']:11.1f} {sim['round_trip_p99_us']:11.1f}")
PY
done
echo "-- blocking only (run.spin_us = 0): round trip"
for spec in "1 5000" "64 2000"; do
  set -- $spec
  ipc=$(run_ipc "$1" "$2" 0 "block-$1")
  python3 -c "import json,sys; s=json.loads(sys.argv[1])['simulator']; print(f\"{sys.argv[2]:<9} p50 {s['round_trip_p50_us']:.1f} us, p99 {s['round_trip_p99_us']:.1f} us\")" "$ipc" "$1"
done
echo "(in-process: sim-server generate, stepping + writing, timed inside the process; 3-proc wall: trainer collect"
echo " wall time, process starts included; 3-proc loop: the simulator's tick loop, first observation to last transition sent)"
