#!/bin/bash
# Tuning from π_priori's critics (SPEC) against fresh critics, adult#003, paper preset data,
# target-100 reward model, 30 tuning epochs, λ = 5 and 25; then 5 ten-day episodes each.
set -euo pipefail
cd "$(dirname "$0")/../.."
targets=100
for critics in prior fresh; do
  . results/critics-probe/common.sh
  tune $out/rm-target100 5,25 $out/$critics
done
nice -n 5 $bin evaluate --data $data --patient adult#003 --policy pid:100 --policy checkpoint:$prior \
  --policy checkpoint:$out/prior/tuned-lambda-5 --policy checkpoint:$out/prior/tuned-lambda-25 \
  --policy checkpoint:$out/fresh/tuned-lambda-5 --policy checkpoint:$out/fresh/tuned-lambda-25 \
  --episodes 5 --out $out/eval
