#!/bin/bash
# How strongly λ acts on the critics of the probes' policies (`trainer critic-scale`):
# adult#003, the paper preset's seed-0 data, every state of it. The checkpoints are the
# probes' (run them first: results/critics-probe/run.sh and run4.sh,
# results/reward-norm-probe/run.sh, run2.sh and run3.sh); the sweeps keep no tuned
# checkpoints. Writes scale.md here. Seconds.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=${TRAINER:-target/release/trainer}
data=runs/bg-targets-paper/cache/data-548712b884b52b6a
c=runs/critics-probe r=runs/reward-norm-probe
nice "$bin" critic-scale --data $data --patient adult#003 \
  runs/bg-targets-paper/cache/prior-08494cb8b01b9290 \
  $c/prior/tuned-lambda-{5,25} $r/none100/tuned-lambda-{1,2.5,5} \
  $c/fresh/tuned-lambda-{5,25} \
  $c/fitted-paper100/tuned-lambda-{1,2.5,5} $c/fitted-paper180/tuned-lambda-{1,2.5,5} \
  $r/paper-prior-standardise $r/paper-standardise100/tuned-lambda-{0.5,1,2.5,5} \
  $r/paper-standardise-fine100/tuned-lambda-{3,3.5,4,4.5} $r/paper-standardise180/tuned-lambda-{0.5,1,2.5,5} \
  | sed 's/| runs\//| /' > results/critic-scale/scale.md
cat results/critic-scale/scale.md
