#!/bin/bash
# How many tuning epochs the quick profile needs (issue 14, item 4): the target-180
# preference (the one whose direction the early quick runs did not reproduce) and the
# README's TIR 2, tuned from the README run's π_priori (80 epochs, SPEC's demonstrator,
# adult#003, seed 0) for 10, 20, 40 and 80 epochs (TIR 2: 10 and 40) at λ = 1 and 5, SPEC's critic start;
# each budget a separate run (a run's batches do not depend on its length), then one
# closed-loop evaluation of all of them beside the PID at 144 and at the preference's target.
# Work goes to runs/tuning-epochs/<preference>/ (not committed; the target-180 labels and
# reward model are trained there, TIR 2 uses RUN's reward model; each training is skipped
# where its folder has `done`); results/tuning-epochs/ holds the tables of its eval folders
# (target180.md, tir2.md and their CSVs).
#
# Usage (from the repository root, after `cargo build --release`; no parameters):
#   [RUN=runs/pipeline] [TRAINER=target/release/trainer] scripts/probes/tuning-epochs.sh
#   RUN      a `trainer pipeline` folder (default runs/pipeline) with data, prior and
#            reward-model
#   TRAINER  the binary
# About an hour beside two sweeps.
set -euo pipefail
. "$(dirname "$0")/lib.sh"
probe_start "" "$@"
bin=${TRAINER:-target/release/trainer}
run=${RUN:-runs/pipeline}
out=runs/tuning-epochs; mkdir -p $out
for f in data prior reward-model; do [ -e $run/$f ] || { echo "no $run/$f: run trainer pipeline first" >&2; exit 1; }; done
for pref in target180 tir2; do
  mkdir -p $out/$pref
  if [ $pref = tir2 ]; then rm=$run/reward-model; else
    rm=$out/$pref/reward-model
    [ -e $out/$pref/labels.csv ] || $bin label --data $run/data --patient adult#003 --preference $pref \
      --labels 10000 --seed 0 --out $out/$pref/labels.csv.new
    [ -e $out/$pref/labels.csv ] || mv $out/$pref/labels.csv.new $out/$pref/labels.csv
    [ -e $rm/done ] || { RAYON_NUM_THREADS=1 nice -n 19 $bin train-reward --data $run/data --patient adult#003 \
      --labels $out/$pref/labels.csv --out $rm 2> $out/$pref/reward-model.log && touch $rm/done; }
  fi
  p=()
  epochs="10 20 40 80"; [ $pref = tir2 ] && epochs="10 40"
  for e in $epochs; do
    d=$out/$pref/epochs-$e
    [ -e $d/done ] || { RAYON_NUM_THREADS=1 nice -n 19 $bin tune --data $run/data --patient adult#003 \
      --prior $run/prior --reward-model $rm --lambda 1,5 --epochs $e --out $d 2> $d.log && touch $d/done; }
    for l in 1 5; do p+=(--policy checkpoint:$d/tuned-lambda-$l); done
  done
  pids=(--policy pid); [ $pref = target180 ] && pids+=(--policy pid:180)
  nice -n 19 $bin evaluate --data $run/data --patient adult#003 "${pids[@]}" \
    --policy checkpoint:$run/prior "${p[@]}" --episodes 5 --out $out/$pref/eval
done
