#!/bin/bash
# run.sh at the paper profile (300 π_priori, 150 tuning epochs) with standardised rewards:
# adult#003, the paper preset's seed-0 data, the target-100 and target-180 reward
# models, the sweep's λ = 0.5, 1, 2.5, 5. The same trainings with our rewards are
# the BG-target sweep's rows (results/bg-targets-paper/results.jsonl), evaluated on the same
# seed and episodes.
set -euo pipefail
cd "$(dirname "$0")/../.."
. results/reward-norm-probe/common.sh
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
