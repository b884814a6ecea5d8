#!/bin/bash
# Fitted critics (π_priori's critics regressed onto the labels' Monte Carlo return before
# the tuning), 30 tuning epochs, adult#003 paper-preset data: λ = 1, 2.5, 5 at target 100
# and target 120, with the PID at each target.
set -euo pipefail
cd "$(dirname "$0")/../.."
critics=fitted
. results/critics-probe/common.sh
tune $out/rm-target100 1,2.5,5 $out/fitted100
tune $out/rm-target120 1,2.5,5 $out/fitted120
p=(); for d in fitted100 fitted120; do for l in 1 2.5 5; do p+=(--policy checkpoint:$out/$d/tuned-lambda-$l); done; done
nice -n 5 $bin evaluate --data $data --patient adult#003 --policy pid:100 --policy pid:120 "${p[@]}" \
  --episodes 5 --out $out/eval3
