#!/bin/bash
# The tuning's critics: tuning from π_priori's critics (SPEC), from fresh critics, or from
# critics fitted to the labels' Monte Carlo return first (`tune_critics = "prior" | "fresh"
# | "fitted"`), then 5 ten-day episodes on the evaluation seed per policy beside the PID.
# Reading: docs/decisions/0029-the-tunings-critics.md; results: results/critics-probe/
# (the evaluation-*.md there are copies of the eval folders' evaluation.md). Work goes to
# runs/critics-probe/ (not committed); each training is skipped where its folder has `done`
# (delete the folder after changing its inputs).
#
# Usage (from the repository root, after `cargo build --release`):
#   [TRAINER=target/release/trainer] scripts/probes/critics-probe.sh VARIANT
# VARIANT (formerly scripts in results/critics-probe/), each on adult#003 (the first four:
# the paper preset's seed-0 data and the paper-profile π_priori of the BG-target sweep's
# cache, runs/bg-targets-paper/cache, and reward models trained as the sweep trains them,
# scripts/probes/probe-reward-model.sh):
#   prior-vs-fresh  (formerly run.sh) π_priori's critics (SPEC) against fresh critics,
#                   target-100 reward model, 30 tuning epochs, λ = 5 and 25; eval in
#                   runs/critics-probe/eval (results/critics-probe/evaluation-run.md);
#                   about 10 min (6 min on the Zen 5 VM).
#   fresh           (formerly run2.sh) fresh critics, 30 tuning epochs: the slider at target
#                   100 (λ = 1, 2.5) and target 120 (λ = 1, 2.5, 5), with the PID at each
#                   target; eval2 (evaluation-run2.md); about 10 min.
#   fitted          (formerly run3.sh) fitted critics (π_priori's critics regressed onto the
#                   labels' Monte Carlo return before the tuning), 30 tuning epochs, λ = 1,
#                   2.5, 5 at target 100 and target 120, with the PID at each target; eval3
#                   (evaluation-run3.md).
#   fitted-paper    (formerly run4.sh) fitted critics at the paper profile: the fitted
#                   start for the paper's 150 tuning epochs instead of 30, λ = 1, 2.5, 5 at
#                   target 100 and target 180, with the PID at each target and π_priori.
#                   During the TD tuning the fitted value sinks and λ grows stronger
#                   (fitted): does it reach the targets by epoch 150, and safely? eval4,
#                   copied to results/critics-probe/evaluation-run4.md; 25 min at nice 0
#                   beside two sweeps.
#   readme-config   (formerly readme-config.sh) the README's configuration (SPEC's
#                   demonstrator, adult#003, quick profile: 10 tuning epochs, TIR 2 labels)
#                   tuned from each start of the critics (prior, fresh, fitted) at λ = 0.5,
#                   1, 2.5, from a README run's π_priori and reward model in RUN (default
#                   runs/pipeline, written by `trainer pipeline`); into
#                   runs/critics-probe/readme, eval there (evaluation-readme-config.md).
# fresh and fitted train the reward models of the targets in $targets (default "100 120",
# taken from the environment where it is set there, as the old scripts did).
set -euo pipefail
. "$(dirname "$0")/lib.sh"
probe_start "prior-vs-fresh fresh fitted fitted-paper readme-config" "$@"

# The shared set-up of the first four variants (formerly common.sh), called after they set
# $critics: the paper-preset adult#003 data and π_priori of the BG-target sweep's cache, the
# config $out/$critics.toml, and the reward models of the targets in $targets (default 100
# 120) in $out/rm-target<T> (trained here as the sweep trains them).
common() {
  bin=${TRAINER:-target/release/trainer}
  c=runs/bg-targets-paper/cache
  data=$c/data-548712b884b52b6a; prior=$c/prior-08494cb8b01b9290
  out=runs/critics-probe; mkdir -p $out
  printf 'tune_critics = "%s"\n' "$critics" > $out/$critics.toml
  . scripts/probes/probe-reward-model.sh
  for t in ${targets:-100 120}; do
    probe_reward_model $out/rm-target$t $t
  done
}

# `tune REWARD_MODEL LAMBDAS FOLDER`: 30 tuning epochs from critics $critics.
tune() { # reward model, λ list, folder
  [ -e $3/done ] && return
  RAYON_NUM_THREADS=2 nice -n 5 $bin tune --data $data --patient adult#003 --config $out/$critics.toml --prior $prior \
    --reward-model $1 --lambda $2 --epochs 30 --out $3 2> $3.log && touch $3/done
}

prior_vs_fresh() {
  targets=100
  for critics in prior fresh; do
    common
    tune $out/rm-target100 5,25 $out/$critics
  done
  nice -n 5 $bin evaluate --data $data --patient adult#003 --policy pid:100 --policy checkpoint:$prior \
    --policy checkpoint:$out/prior/tuned-lambda-5 --policy checkpoint:$out/prior/tuned-lambda-25 \
    --policy checkpoint:$out/fresh/tuned-lambda-5 --policy checkpoint:$out/fresh/tuned-lambda-25 \
    --episodes 5 --out $out/eval
}

fresh() {
  critics=fresh
  common
  tune $out/rm-target100 1,2.5 $out/fresh100
  tune $out/rm-target120 1,2.5,5 $out/fresh120
  nice -n 5 $bin evaluate --data $data --patient adult#003 --policy pid:100 --policy pid:120 \
    --policy checkpoint:$out/fresh100/tuned-lambda-1 --policy checkpoint:$out/fresh100/tuned-lambda-2.5 \
    --policy checkpoint:$out/fresh120/tuned-lambda-1 --policy checkpoint:$out/fresh120/tuned-lambda-2.5 \
    --policy checkpoint:$out/fresh120/tuned-lambda-5 --episodes 5 --out $out/eval2
}

fitted() {
  critics=fitted
  common
  tune $out/rm-target100 1,2.5,5 $out/fitted100
  tune $out/rm-target120 1,2.5,5 $out/fitted120
  p=(); for d in fitted100 fitted120; do for l in 1 2.5 5; do p+=(--policy checkpoint:$out/$d/tuned-lambda-$l); done; done
  nice -n 5 $bin evaluate --data $data --patient adult#003 --policy pid:100 --policy pid:120 "${p[@]}" \
    --episodes 5 --out $out/eval3
}

fitted_paper() {
  critics=fitted targets="100 180"
  common
  p=()
  for t in 100 180; do
    d=$out/fitted-paper$t
    [ -e $d/done ] || { RAYON_NUM_THREADS=1 $bin tune --data $data --patient adult#003 --config $out/$critics.toml \
      --prior $prior --reward-model $out/rm-target$t --lambda 1,2.5,5 --epochs 150 --out $d 2> $d.log && touch $d/done; }
    for l in 1 2.5 5; do p+=(--policy checkpoint:$d/tuned-lambda-$l); done
  done
  $bin evaluate --data $data --patient adult#003 --policy pid:100 --policy pid:180 --policy checkpoint:$prior "${p[@]}" \
    --episodes 5 --out $out/eval4
  cp $out/eval4/evaluation.md results/critics-probe/evaluation-run4.md
}

readme_config() {
  bin=${TRAINER:-target/release/trainer}
  run=${RUN:-runs/pipeline}
  out=runs/critics-probe/readme; mkdir -p $out
  p=()
  for critics in prior fresh fitted; do
    printf 'tune_critics = "%s"\n' $critics > $out/$critics.toml
    [ -e $out/$critics/done ] || { RAYON_NUM_THREADS=2 nice -n 5 $bin tune --data $run/data --patient adult#003 \
      --config $out/$critics.toml --prior $run/prior --reward-model $run/reward-model --lambda 0.5,1,2.5 --epochs 10 \
      --out $out/$critics 2> $out/$critics.log && touch $out/$critics/done; }
    for l in 0.5 1 2.5; do p+=(--policy checkpoint:$out/$critics/tuned-lambda-$l); done
  done
  nice -n 5 $bin evaluate --data $run/data --patient adult#003 --policy pid --policy checkpoint:$run/prior "${p[@]}" \
    --episodes 5 --out $out/eval
}

case "$1" in
  prior-vs-fresh) prior_vs_fresh ;;
  fresh) fresh ;;
  fitted) fitted ;;
  fitted-paper) fitted_paper ;;
  readme-config) readme_config ;;
esac
