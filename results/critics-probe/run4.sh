#!/bin/bash
# Fitted critics at the paper profile: run3.sh's start (π_priori's critics regressed onto the
# labels' Monte Carlo return first) for the paper's 150 tuning epochs instead of 30,
# adult#003 paper-preset data, λ = 1, 2.5, 5 at target 100 and target 180, with the PID at
# each target. During the TD tuning the fitted value sinks and λ grows stronger (run3.sh):
# does it reach the targets by epoch 150, and safely?
set -euo pipefail
cd "$(dirname "$0")/../.."
critics=fitted targets="100 180"
. results/critics-probe/common.sh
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
