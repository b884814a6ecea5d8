#!/usr/bin/env python3
"""Transitions per second through the three processes against the in-process cohort engine.

For each cohort size, every round runs `sim-server generate` (in-process: the same cohort,
PID demonstrator and CSV dataset in one process, timed inside the process) and
`trainer collect` (sim-server serve + controller serve + the recorder over iceoryx2),
alternating which goes first so that a drift in machine speed (CPU steal on a shared host)
hits both alike. The ratio is taken per round and summarised by its median and range; the
absolute rates are medians. Both datasets are written to the same folder (tmpfs by default,
so the disk's speed does not enter a comparison of the two paths). Then the observation ->
dose round trip with waiting that blocks only (run.spin_us = 0).

Usage: ipc_throughput.py BIN_DIR [--rounds R] [--dir DIR] [--sizes 1:20000,64:2000,1024:600]
"""
import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile


def run_inprocess(bin_dir, work, n, ticks):
    out = os.path.join(work, f"inproc-{n}")
    text = subprocess.run(
        [os.path.join(bin_dir, "sim-server"), "generate", "--patients", "adult#003", "--copies", str(n),
         "--samples", str(ticks), "--out", out, "--force"],
        check=True, capture_output=True, text=True).stdout
    shutil.rmtree(out, ignore_errors=True)
    m = re.search(r"wrote (\d+) transitions in ([0-9.]+) s", text)
    return int(m.group(1)) / float(m.group(2))


def run_ipc(bin_dir, work, n, ticks, spin_us, tag):
    cfg = os.path.join(work, f"{tag}.toml")
    with open(cfg, "w") as f:
        f.write(f'[run]\nname = "bench-{os.getpid()}-{tag}"\npatients = "adult#003"\ncopies = {n}\n'
                f"ticks = {ticks}\nspin_us = {spin_us}\nflush_every_ticks = 1000\n")
    out = os.path.join(work, tag)
    proc = subprocess.run(
        [os.path.join(bin_dir, "trainer"), "collect", "--config", cfg, "--out", out, "--force"],
        capture_output=True, text=True)
    shutil.rmtree(out, ignore_errors=True)
    if proc.returncode != 0:
        sys.exit(f"trainer collect failed ({n} patients):\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("bin_dir")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--dir", default="/dev/shm" if os.access("/dev/shm", os.W_OK) else tempfile.gettempdir())
    ap.add_argument("--sizes", default="1:20000,64:2000,1024:600")
    args = ap.parse_args()
    work = tempfile.mkdtemp(prefix="paint-rs-ipc-bench.", dir=args.dir)
    try:
        sizes = [tuple(int(x) for x in s.split(":")) for s in args.sizes.split(",")]
        print(f"{args.rounds} rounds per size, datasets in {args.dir}")
        print(f"{'patients':<9} {'ticks':<6} {'in-process/s':>12} {'3-proc wall/s':>13} {'ratio (range)':>19} "
              f"{'3-proc loop/s':>13} {'ratio':>6} {'rtt p50 us':>10} {'rtt p99 us':>10} {'rec wait s':>10}")
        results = []
        for n, ticks in sizes:
            rows = []
            for r in range(args.rounds):
                if r % 2 == 0:
                    base = run_inprocess(args.bin_dir, work, n, ticks)
                    ipc = run_ipc(args.bin_dir, work, n, ticks, 200, f"ipc-{n}")
                else:
                    ipc = run_ipc(args.bin_dir, work, n, ticks, 200, f"ipc-{n}")
                    base = run_inprocess(args.bin_dir, work, n, ticks)
                sim = ipc["simulator"]
                rows.append({"in_process_per_s": base, "wall_per_s": ipc["transitions_per_s"],
                             "loop_per_s": sim["transitions_per_s"], "rtt_p50_us": sim["round_trip_p50_us"],
                             "rtt_p99_us": sim["round_trip_p99_us"], "recorder_wait_s": sim.get("recorder_wait_s", 0.0)})
            med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
            wall_ratios = [r["wall_per_s"] / r["in_process_per_s"] for r in rows]
            loop_ratios = [r["loop_per_s"] / r["in_process_per_s"] for r in rows]
            med["wall_ratio"], med["loop_ratio"] = statistics.median(wall_ratios), statistics.median(loop_ratios)
            med["wall_ratio_min"], med["wall_ratio_max"] = min(wall_ratios), max(wall_ratios)
            rng = f"{med['wall_ratio']:.2f} ({min(wall_ratios):.2f}-{max(wall_ratios):.2f})"
            print(f"{n:<9} {ticks:<6} {med['in_process_per_s']:12.0f} {med['wall_per_s']:13.0f} {rng:>19} "
                  f"{med['loop_per_s']:13.0f} {med['loop_ratio']:6.2f} {med['rtt_p50_us']:10.1f} "
                  f"{med['rtt_p99_us']:10.1f} {med['recorder_wait_s']:10.3f}", flush=True)
            results.append({"patients": n, "ticks": ticks, "rounds": rows, "median": med})
        print("-- blocking only (run.spin_us = 0): round trip")
        blocking = []
        for n, ticks in [(1, 5000), (64, 2000)]:
            sim = run_ipc(args.bin_dir, work, n, ticks, 0, f"block-{n}")["simulator"]
            print(f"{n:<9} p50 {sim['round_trip_p50_us']:.1f} us, p99 {sim['round_trip_p99_us']:.1f} us", flush=True)
            blocking.append({"patients": n, "rtt_p50_us": sim["round_trip_p50_us"], "rtt_p99_us": sim["round_trip_p99_us"]})
        print("(in-process: sim-server generate, stepping + writing, timed inside the process; 3-proc wall: trainer"
              " collect's wall time, the three processes' start included; 3-proc loop: the simulator's tick loop,"
              " first observation to last transition sent; ratio: per round, median (range); rec wait: time the"
              " simulator spent sending transitions, a full recorder queue included)")
        print(json.dumps({"sizes": results, "blocking": blocking}))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
