#!/bin/bash
# Standardised rewards against ours (issue 16, item 4): does the authors' reward
# standardisation (td3bc.reward_norm = "standardise": (r − mean)/sd, then the division by
# the reward scale) make λ ≤ 5 reach the BG targets? adult#003 on the paper preset's seed-0
# data (the BG-target sweep's cache, runs/bg-targets-paper/cache: the data, and the paper
# profile's and the medium sweeps' adult#003 π_priori), the target-100 and target-180
# reward models in runs/reward-norm-probe/rm-target100 and rm-target180, trained here as
# the sweep trains them (10,000 labels, seed 0, the paper's reward-model config;
# scripts/probes/probe-reward-model.sh), not looked up in the cache, which holds SPEC's
# demonstrator's models for adult#003 as well. Then one evaluation (5 ten-day episodes on
# the evaluation seed), copied to results/reward-norm-probe/. Reading:
# docs/decisions/0030-the-rewards-offset.md. Work goes to runs/reward-norm-probe/ (not
# committed); each training is skipped where its folder has `done` (delete the folder after
# changing its inputs).
#
# Usage (from the repository root, after `cargo build --release`; TRAINER must be a build
# from the commit that added td3bc.reward_norm or later):
#   [TRAINER=target/release/trainer] scripts/probes/reward-norm-probe.sh VARIANT
# VARIANT (formerly scripts in results/reward-norm-probe/):
#   medium      (formerly run.sh) standardised rewards against ours at the `medium` budget
#               (80 π_priori, 40 tuning epochs), λ = 1, 2.5, 5 at targets 100 and 180; the
#               PID at 100, 144 and 180 and both π_priori in the same evaluation;
#               results/reward-norm-probe/evaluation.md; 14 min (Zen 5 VM, one thread at
#               nice 0 beside two nice-19 sweeps).
#   paper       (formerly run2.sh) the medium variant at the paper profile (300 π_priori,
#               150 tuning epochs) with standardised rewards only, the sweep's λ = 0.5, 1,
#               2.5, 5. The same trainings with our rewards are the BG-target sweep's rows
#               (results/bg-targets-paper/results.jsonl), evaluated on the same seed and
#               episodes; evaluation-run2.md; 30 min.
#   paper-fine  (formerly run3.sh) the paper variant's standardised rewards on a finer λ
#               grid between 2.5 (target 100: mean CGM 143.8, no failed episode) and 5
#               (113.1, every episode failed): λ = 3, 3.5, 4, 4.5, from the paper variant's
#               standardised π_priori (run `paper` first). Is there a λ that reaches the
#               PID's mean CGM (125.0 at 100, 181.9 at 180; ±5 mg/dL) without failed
#               episodes, and how wide is it? Also tunes the paper variant's target-180
#               λ = 2.5 and 5 again with this reward model; evaluation-run3.md; 26 min.
set -euo pipefail
. "$(dirname "$0")/lib.sh"
probe_start "medium paper paper-fine" "$@"

# The shared set-up (formerly common.sh): the data, $out, and the two reward models.
common() {
  bin=${TRAINER:-target/release/trainer}
  c=runs/bg-targets-paper/cache
  data=$c/data-548712b884b52b6a
  out=runs/reward-norm-probe; mkdir -p $out
  . scripts/probes/probe-reward-model.sh
  for t in 100 180; do
    probe_reward_model $out/rm-target$t $t
  done
}

# `run FOLDER COMMAND...`: the trainer's COMMAND with --out FOLDER, on one thread; skipped
# where FOLDER/done exists.
run() { # folder, command...
  local d=$1; shift
  [ -e $d/done ] && return
  RAYON_NUM_THREADS=1 "$bin" "$@" --out $d 2> $d.log && touch $d/done
}

medium() {
  common
  prior=$c/prior-0196d9dc08758ed3 # the medium sweeps' adult#003 π_priori
  printf 'profile = "medium"\nprior_epochs = 80\ntune_epochs = 40\n[td3bc]\nreward_norm = "%s"\n' standardise > $out/standardise.toml
  printf 'profile = "medium"\nprior_epochs = 80\ntune_epochs = 40\n' > $out/none.toml
  run $out/prior-standardise train-prior --data $data --patient adult#003 --config $out/standardise.toml
  p=()
  for norm in none standardise; do
    pr=$prior; [ $norm = standardise ] && pr=$out/prior-standardise
    for t in 100 180; do
      run $out/$norm$t tune --data $data --patient adult#003 --config $out/$norm.toml --prior $pr \
        --reward-model $out/rm-target$t --lambda 1,2.5,5
      for l in 1 2.5 5; do p+=(--policy checkpoint:$out/$norm$t/tuned-lambda-$l); done
    done
  done
  "$bin" evaluate --data $data --patient adult#003 --policy pid:100 --policy pid:144 --policy pid:180 \
    --policy checkpoint:$prior --policy checkpoint:$out/prior-standardise "${p[@]}" --episodes 5 --out $out/eval
  cp $out/eval/evaluation.md results/reward-norm-probe/evaluation.md
}

paper() {
  common
  prior=$c/prior-08494cb8b01b9290 # the paper profile's adult#003 π_priori
  printf 'profile = "paper"\nprior_epochs = 300\ntune_epochs = 150\n[td3bc]\nreward_norm = "standardise"\n' > $out/paper-standardise.toml
  run $out/paper-prior-standardise train-prior --data $data --patient adult#003 --config $out/paper-standardise.toml
  p=()
  for t in 100 180; do
    run $out/paper-standardise$t tune --data $data --patient adult#003 --config $out/paper-standardise.toml \
      --prior $out/paper-prior-standardise --reward-model $out/rm-target$t --lambda 0.5,1,2.5,5
    for l in 0.5 1 2.5 5; do p+=(--policy checkpoint:$out/paper-standardise$t/tuned-lambda-$l); done
  done
  "$bin" evaluate --data $data --patient adult#003 --policy pid:100 --policy pid:144 --policy pid:180 \
    --policy checkpoint:$prior --policy checkpoint:$out/paper-prior-standardise "${p[@]}" --episodes 5 --out $out/eval2
  cp $out/eval2/evaluation.md results/reward-norm-probe/evaluation-run2.md
}

paper_fine() {
  common
  [ -e $out/paper-prior-standardise/done ] || { echo "run scripts/probes/reward-norm-probe.sh paper first: it trains the standardised π_priori" >&2; exit 1; }
  p=()
  for t in 100 180; do
    run $out/paper-standardise-fine$t tune --data $data --patient adult#003 --config $out/paper-standardise.toml \
      --prior $out/paper-prior-standardise --reward-model $out/rm-target$t --lambda 3,3.5,4,4.5
    for l in 3 3.5 4 4.5; do p+=(--policy checkpoint:$out/paper-standardise-fine$t/tuned-lambda-$l); done
  done
  # the paper variant's target-180 λ = 2.5 and 5 once more with this reward model (the
  # recorded paper run used the sweep cache's, trained on the AVX2 CPU), so the finer
  # grid's target-180 column has one model
  run $out/paper-standardise180-here tune --data $data --patient adult#003 --config $out/paper-standardise.toml \
    --prior $out/paper-prior-standardise --reward-model $out/rm-target180 --lambda 2.5,5
  for l in 2.5 5; do p+=(--policy checkpoint:$out/paper-standardise180-here/tuned-lambda-$l); done
  "$bin" evaluate --data $data --patient adult#003 --policy pid:100 --policy pid:180 \
    --policy checkpoint:$out/paper-prior-standardise "${p[@]}" --episodes 5 --out $out/eval3
  cp $out/eval3/evaluation.md results/reward-norm-probe/evaluation-run3.md
}

case "$1" in
  medium) medium ;;
  paper) paper ;;
  paper-fine) paper_fine ;;
esac
