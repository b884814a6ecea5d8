#!/bin/bash
# Tuning from π_priori's critics (SPEC) against fresh critics, adult#003, paper preset data,
# target-100 reward model, 30 tuning epochs, λ = 5 and 25; then 5 ten-day episodes each.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=${TRAINER:-target/release/trainer}
c=runs/bg-targets-paper/cache
data=$c/data-548712b884b52b6a; prior=$c/prior-08494cb8b01b9290; rm_=$c/reward-97dd5d55ba61a243
out=runs/critics-probe; mkdir -p $out
printf 'tune_critics = "fresh"\n' > $out/fresh.toml
printf 'tune_critics = "prior"\n' > $out/prior.toml
for mode in prior fresh; do
  [ -e $out/$mode/tuned-lambda-25/checkpoint.json ] && continue
  RAYON_NUM_THREADS=2 nice -n 5 $bin tune --data $data --patient adult#003 --config $out/$mode.toml --prior $prior \
    --reward-model $rm_ --lambda 5,25 --epochs 30 --out $out/$mode 2> $out/$mode.log
done
nice -n 5 $bin evaluate --data $data --patient adult#003 --policy pid:100 --policy checkpoint:$prior \
  --policy checkpoint:$out/prior/tuned-lambda-5 --policy checkpoint:$out/prior/tuned-lambda-25 \
  --policy checkpoint:$out/fresh/tuned-lambda-5 --policy checkpoint:$out/fresh/tuned-lambda-25 \
  --episodes 5 --out $out/eval
