#!/usr/bin/env python3
"""A/B of two builds' three-process path: for each of two binary folders (e.g. the release
folders of two commits), in alternating rounds, the in-process rate (`sim-server generate`)
and the three-process rate (`trainer collect`), so both builds see the same machine speed.
Prints each build's medians, its per-round ratio (median and range), and new/old of the
three-process rate.

Usage: ipc_ab.py OLD_BIN_DIR NEW_BIN_DIR [PATIENTS] [TICKS] [ROUNDS]   (default 1024 600 5)
"""
import importlib.util
import os
import shutil
import statistics
import sys
import tempfile

spec = importlib.util.spec_from_file_location("bench", os.path.join(os.path.dirname(__file__), "ipc_throughput.py"))
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    bins = {"old": sys.argv[1], "new": sys.argv[2]}
    n, ticks, rounds = (int(a) for a in (sys.argv[3:] + ["1024", "600", "5"][len(sys.argv) - 3:])[:3])
    work = tempfile.mkdtemp(prefix="paint-rs-ipc-ab.", dir="/dev/shm" if os.access("/dev/shm", os.W_OK) else None)
    res = {k: [] for k in bins}
    try:
        for r in range(rounds):
            for k in (list(bins) if r % 2 == 0 else list(bins)[::-1]):
                base = bench.run_inprocess(bins[k], work, n, ticks)
                ipc = bench.run_ipc(bins[k], work, n, ticks, 200, f"ab-{k}")
                res[k].append((base, ipc["transitions_per_s"]))
                print(f"round {r} {k}: in-process {base:.0f}/s, 3-proc {ipc['transitions_per_s']:.0f}/s, "
                      f"ratio {ipc['transitions_per_s'] / base:.3f}", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    for k, v in res.items():
        ratios = [w / i for i, w in v]
        print(f"{k} ({bins[k]}): in-process {statistics.median(i for i, _ in v):.0f}/s, 3-proc "
              f"{statistics.median(w for _, w in v):.0f}/s, ratio {statistics.median(ratios):.3f} "
              f"({min(ratios):.3f}-{max(ratios):.3f})")
    old, new = (statistics.median(w for _, w in res[k]) for k in ("old", "new"))
    print(f"3-proc new/old: {new / old:.3f}")


if __name__ == "__main__":
    main()
