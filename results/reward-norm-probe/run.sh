#!/bin/bash
# Standardised rewards (td3bc.reward_norm = "standardise": the authors' (r − mean)/sd, then
# the division by the reward scale) against ours, at the `medium` budget (80 π_priori, 40
# tuning epochs): adult#003 on the paper preset's seed-0 data, the target-100 and target-180
# reward models, λ = 1, 2.5, 5; the PID at 100, 144 and 180 and
# both π_priori in the same evaluation (5 ten-day episodes on the evaluation seed).
set -euo pipefail
cd "$(dirname "$0")/../.."
. results/reward-norm-probe/common.sh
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
