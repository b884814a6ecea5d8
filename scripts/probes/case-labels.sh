#!/bin/bash
# How much of each case study's labels the reward model can explain, against a BG target's
# (issue 16, item 3b): the variance of the simulated labels (`trainer label`, 10,000 labels,
# seed 0, the sweeps' segments) and the held-out MSE of the reward model trained on them
# (`trainer train-reward --profile paper`, seed 0: the sweeps' model), so R² = 1 − MSE /
# variance; and the share of labels above the floor (−1 after the min–max scaling). Target
# 100, meal and compression for each of the paper's three patients on the paper preset's
# seed-0 data (the compression labels on the data with compression lows). Reads the
# datasets of runs/bg-targets-paper/cache (the BG-target sweep's); works in
# ${TMPDIR:-/tmp}/paint-rs-case-labels; prints the Markdown table on stdout, the table of
# results/case-labels/r2.md. Reading: docs/decisions/0031-the-case-studies-labels.md.
#
# Usage (from the repository root, after `cargo build --release`; no parameters):
#   [TRAINER=target/release/trainer] scripts/probes/case-labels.sh > results/case-labels/r2.md
# ≈ 10 min on one core.
set -euo pipefail
. "$(dirname "$0")/lib.sh"
probe_start "" "$@"
bin=${TRAINER:-target/release/trainer}
c=runs/bg-targets-paper/cache
out=${TMPDIR:-/tmp}/paint-rs-case-labels; mkdir -p "$out"
echo "| patient | labels | variance | reward model's held-out MSE | R² | labels above −0.99 |"
echo "|---|---|---|---|---|---|"
for p in "adolescent#006 683c0bb411a13d1d 62573fd97dc1fd6b" "adult#003 548712b884b52b6a 4796efcd8dddb2aa" "child#004 4170af92da6b22c5 89d3aa8a694fcbe3"; do
  set -- $p
  for pref in target100 meal compression; do
    data=$c/data-$2; [ $pref = compression ] && data=$c/data-$3 # the compression-lows data
    "$bin" label --data $data --patient $1 --preference $pref --out "$out/$pref-$1.csv" > /dev/null
    rm -rf "$out/rm-$pref-$1" # trained afresh on the labels just written
    "$bin" train-reward --data $data --patient $1 --profile paper --labels "$out/$pref-$1.csv" --out "$out/rm-$pref-$1" > /dev/null 2>&1
    python3 - "$out/$pref-$1.csv" "$out/rm-$pref-$1/reward_model.json" "$1" "$pref" <<'PY'
import csv, json, statistics, sys
labels, model, patient, pref = sys.argv[1:]
v = [float(r["reward"]) for r in csv.DictReader(open(labels))]
mse = json.load(open(model))["training"]["best_holdout_mse"]
var = statistics.pvariance(v)
print(f"| {patient} | {pref} | {var:.5f} | {mse:.2e} | {1 - mse / var:.3f} | {sum(x > -0.99 for x in v) / len(v):.1%} |")
PY
  done
done
