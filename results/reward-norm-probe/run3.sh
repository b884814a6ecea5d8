#!/bin/bash
# run2.sh's standardised rewards on a finer λ grid between 2.5 (target 100: mean CGM 143.8,
# no failed episode) and 5 (113.1, every episode failed): λ = 3, 3.5, 4, 4.5 at the paper
# profile, adult#003, the paper preset's seed-0 data, the target-100 and target-180 reward
# models and run2.sh's standardised π_priori. Is there a λ that reaches the PID's mean CGM
# (125.0 at 100, 181.9 at 180; ±5 mg/dL) without failed episodes, and how wide is it?
set -euo pipefail
cd "$(dirname "$0")/../.."
. results/reward-norm-probe/common.sh
[ -e $out/paper-prior-standardise/done ] || { echo "run run2.sh first: it trains the standardised π_priori" >&2; exit 1; }
p=()
for t in 100 180; do
  run $out/paper-standardise-fine$t tune --data $data --patient adult#003 --config $out/paper-standardise.toml \
    --prior $out/paper-prior-standardise --reward-model $out/rm-target$t --lambda 3,3.5,4,4.5
  for l in 3 3.5 4 4.5; do p+=(--policy checkpoint:$out/paper-standardise-fine$t/tuned-lambda-$l); done
done
# run2's target-180 λ = 2.5 and 5 once more with this reward model (run2's used the sweep
# cache's, trained on the AVX2 CPU), so the finer grid's target-180 column has one model
run $out/paper-standardise180-here tune --data $data --patient adult#003 --config $out/paper-standardise.toml \
  --prior $out/paper-prior-standardise --reward-model $out/rm-target180 --lambda 2.5,5
for l in 2.5 5; do p+=(--policy checkpoint:$out/paper-standardise180-here/tuned-lambda-$l); done
"$bin" evaluate --data $data --patient adult#003 --policy pid:100 --policy pid:180 \
  --policy checkpoint:$out/paper-prior-standardise "${p[@]}" --episodes 5 --out $out/eval3
cp $out/eval3/evaluation.md results/reward-norm-probe/evaluation-run3.md
