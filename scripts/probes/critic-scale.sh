#!/bin/bash
# How strongly λ acts on the critics of the probes' policies (`trainer critic-scale`):
# adult#003, the paper preset's seed-0 data, every state of it. The checkpoints are the
# probes' (run them first: scripts/probes/critics-probe.sh prior-vs-fresh and fitted-paper,
# scripts/probes/reward-norm-probe.sh medium, paper and paper-fine); the sweeps keep no tuned
# checkpoints. Then π_priori of each patient (the BG-target sweeps' cache), and SPEC's
# start at the paper profile (the tuned trials of runs/bg-targets-paper-seeds12). Writes
# results/critic-scale/scale.md (and prints it). Reading:
# docs/decisions/0029-the-tunings-critics.md, bullet "Measured on the critics themselves".
#
# Usage (from the repository root, after `cargo build --release`; no parameters):
#   [TRAINER=target/release/trainer] scripts/probes/critic-scale.sh
# Seconds.
set -euo pipefail
. "$(dirname "$0")/lib.sh"
probe_start "" "$@"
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
# π_priori of each median patient at the paper profile (seed 0; seeds 1–2 of two patients)
printf '\nπ_priori (paper profile) of each patient and seed:\n\n' >> results/critic-scale/scale.md
cache=runs/bg-targets-paper/cache
first=1
for x in "adolescent#006 0 prior-7b0191283ad0aa17 data-683c0bb411a13d1d" "adult#003 0 prior-08494cb8b01b9290 data-548712b884b52b6a" \
  "child#004 0 prior-88ec4d227f683b06 data-4170af92da6b22c5" "adolescent#006 1 prior-e9270d5592d98e0c data-af4abe0b11d8f064" \
  "adolescent#006 2 prior-3c2ba8dd1ab38376 data-2e867209b068093f" "adult#003 1 prior-4a5870457b0adca1 data-e1469db59903b98b"; do
  set -- $x
  nice "$bin" critic-scale --data $cache/$4 --patient "$1" $cache/$3 | tail -n +$((first ? 1 : 3)) \
    | sed "s/^| runs\/bg-targets-paper\/cache\//| $1 seed $2 /" >> results/critic-scale/scale.md
  first=0
done
# SPEC's start at the paper profile (150 tuning epochs): the seeds 1–2 BG-target folder
# keeps its tuned checkpoints (adult#003 seed 1 target 100; adolescent#006 seed 1 targets
# 100 and 160; λ = 0.5, 1, 2.5, 5)
printf '\nSPEC'"'"'s start at the paper profile (trials of runs/bg-targets-paper-seeds12):\n\n' >> results/critic-scale/scale.md
t=runs/bg-targets-paper-seeds12/trials
row() { # patient, seed, preference, data key, tuned trial ids (λ = 0.5, 1, 2.5, 5)
  local patient=$1 seed=$2 pref=$3 data=$4; shift 4
  nice "$bin" critic-scale --data $cache/$data --patient "$patient" "${@/#/$t/}" | tail -n +$((first ? 1 : 3)) \
    | sed "s/^| runs\/bg-targets-paper-seeds12\/trials\//| $patient seed $seed $pref /"
  first=0
}
first=1
{
  row adult#003 1 target100 data-e1469db59903b98b ca586884a005c2b2-tuned 1a4903d6be4b19f8-tuned a66cc0a79f4521d7-tuned 0e3a70f909adaa16-tuned
  row adolescent#006 1 target100 data-af4abe0b11d8f064 147361aa897419de-tuned 1ec9211d59562dfd-tuned 31cfa36011938283-tuned f965f3aabceb8dea-tuned
  row adolescent#006 1 target160 data-af4abe0b11d8f064 f58d545a198549cb-tuned a9d07d07bcc3e5b2-tuned 97cc4a4e89c2d6bf-tuned 818f409b334537ec-tuned
} >> results/critic-scale/scale.md
cat results/critic-scale/scale.md
