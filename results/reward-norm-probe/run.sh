#!/bin/bash
# Standardised rewards (td3bc.reward_norm = "standardise": the authors' (r − mean)/sd, then
# the division by the reward scale) against ours, at the `medium` budget (80 π_priori, 40
# tuning epochs): adult#003 on the paper preset's seed-0 data, the target-100 and target-180
# reward models, λ = 1, 2.5, 5; the PID at 100, 144 and 180 and
# both π_priori in the same evaluation (5 ten-day episodes on the evaluation seed).
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=${TRAINER:-target/release/trainer}
c=runs/bg-targets-paper/cache
data=$c/data-548712b884b52b6a; prior=$c/prior-0196d9dc08758ed3 # the medium sweeps' adult#003 π_priori
out=runs/reward-norm-probe; mkdir -p $out
printf 'profile = "medium"\nprior_epochs = 80\ntune_epochs = 40\n[td3bc]\nreward_norm = "%s"\n' standardise > $out/standardise.toml
printf 'profile = "medium"\nprior_epochs = 80\ntune_epochs = 40\n' > $out/none.toml
run() { # folder, command... (a folder with `done` is not run again: delete it after changing the inputs)
  local d=$1; shift
  [ -e $d/done ] && return
  RAYON_NUM_THREADS=1 "$bin" "$@" --out $d 2> $d.log && touch $d/done
}
# the paper preset's target-100 and target-180 reward models, as the sweep trains them (10,000
# labels, seed 0, the paper's reward-model config): trained here, not looked up in the cache,
# which holds SPEC's demonstrator's models for adult#003 as well
for t in 100 180; do
  # written under another name and moved into place, so an interrupted run leaves no half file
  [ -e $out/labels-target$t.csv ] || { "$bin" label --data $data --patient adult#003 --preference target$t \
    --out $out/labels-target$t.csv.part > /dev/null && mv $out/labels-target$t.csv.part $out/labels-target$t.csv; }
  run $out/rm-target$t train-reward --data $data --patient adult#003 --profile paper --labels $out/labels-target$t.csv
done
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
