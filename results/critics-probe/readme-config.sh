#!/bin/bash
# The README's configuration (SPEC's demonstrator, adult#003, quick profile: 10 tuning
# epochs, TIR 2 labels) tuned with each start of the critics, from a README run's π_priori
# and reward model in RUN (default runs/pipeline, written by `trainer pipeline`).
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=${TRAINER:-target/release/trainer}
run=${RUN:-runs/pipeline}
out=runs/critics-probe/readme; mkdir -p $out
p=()
for critics in prior fresh fitted; do
  printf 'tune_critics = "%s"\n' $critics > $out/$critics.toml
  [ -e $out/$critics/done ] || { RAYON_NUM_THREADS=2 nice -n 5 $bin tune --data $run/data --patient adult#003 \
    --config $out/$critics.toml --prior $run/prior --reward-model $run/reward-model --lambda 0.5,1,2.5 --epochs 10 \
    --out $out/$critics 2> $out/$critics.log && touch $out/$critics/done; }
  for l in 0.5 1 2.5; do p+=(--policy checkpoint:$out/$critics/tuned-lambda-$l); done
done
nice -n 5 $bin evaluate --data $run/data --patient adult#003 --policy pid --policy checkpoint:$run/prior "${p[@]}" \
  --episodes 5 --out $out/eval
