#!/bin/bash
# Fresh critics, 30 tuning epochs, adult#003 paper-preset data: the slider at target 100
# (λ = 1, 2.5) and target 120 (λ = 1, 2.5, 5), with the PID at each target.
set -euo pipefail
cd "$(dirname "$0")/../.."
critics=fresh
. results/critics-probe/common.sh
tune $out/rm-target100 1,2.5 $out/fresh100
tune $out/rm-target120 1,2.5,5 $out/fresh120
nice -n 5 $bin evaluate --data $data --patient adult#003 --policy pid:100 --policy pid:120 \
  --policy checkpoint:$out/fresh100/tuned-lambda-1 --policy checkpoint:$out/fresh100/tuned-lambda-2.5 \
  --policy checkpoint:$out/fresh120/tuned-lambda-1 --policy checkpoint:$out/fresh120/tuned-lambda-2.5 \
  --policy checkpoint:$out/fresh120/tuned-lambda-5 --episodes 5 --out $out/eval2
