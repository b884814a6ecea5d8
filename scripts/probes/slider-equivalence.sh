#!/usr/bin/env bash
# The slider's conditioned actor against members tuned for one λ each (issue 38, item 3),
# on the departure table's data, π_priori (80 epochs) and target-100 reward models (the
# same commands as scripts/probes/slider-departure.sh, made here when missing): one
# ensemble of the conditioned actor and five members (λ = 1 … 5, `--fixed-lambdas`), 150
# tuning epochs (runs/cfg/equiv.toml: profile = "quick", prior_epochs = 80,
# tune_epochs = 150, [slider] without the high guard, as the committed tables ran), then
# the conditioned actor's 6-point λ-curve beside the PID at 100 and the five members'
# evaluations, all on the same 5 ten-day episodes (those of the dataset's seed 0, whatever
# the tuning seed). SEED (default 0) is the tuning seed:
# the same data, π_priori and reward model tuned again from another batch stream and
# initial noise, which measures how far two tunings at one λ fall apart (the noise floor
# of the equivalence). Work in runs/equiv-<p>/ (seed 0) or runs/equiv-<p>-s<SEED>/; the
# tables are copied by hand to results/slider-equivalence/<p>/. Resumable.
#   [TRAINER=…] [SEED=1] [PATIENTS="adolescent_006 child_004"] scripts/probes/slider-equivalence.sh
# (from the repository root, after `cargo build --release`; about 50 minutes a patient and
# seed on 2 cores beside a sweep)
set -euo pipefail
case "${1:-}" in -h | --help) sed -n '2,/^[^#]/s/^# \{0,1\}//p' "$0"; exit 0 ;; esac
cd "$(dirname "$0")/../.."
B=${CARGO_TARGET_DIR:-${TMPDIR:-/tmp}/paint-rs-target}/release
T=${TRAINER:-$B/trainer}
S=${SEED:-0}
W=runs/slider-departure
mkdir -p runs/cfg
# as the committed tables ran: before the high guard (docs/decisions/0044-the-high-guard.md)
printf 'profile = "quick"\nprior_epochs = 80\ntune_epochs = 150\n[slider]\nhigh_guard_mg_dl = "off"\n' > runs/cfg/equiv.toml
for p in ${PATIENTS:-adolescent_006 child_004}; do
  name=${p/_/#}
  D=$W/$p/data P=$W/$p/prior R=$W/$p/target100
  RM=$R/reward-model
  O=runs/equiv-$p
  [ "$S" = 0 ] || O=$O-s$S
  [ -f $D/dataset.json ] || nice "$B/sim-server" generate --patients "$name" --samples 100000 --seed 0 --sim-preset paper --out $D --force
  [ -f $P/checkpoint.json ] || nice $T train-prior --data $D --patient "$name" --profile medium --out $P
  mkdir -p $R
  [ -f $R/labels.csv ] || nice $T label --data $D --patient "$name" --preference target100 --out $R/labels.csv
  [ -f $RM/reward_model.json ] || nice $T train-reward --data $D --patient "$name" --profile medium --labels $R/labels.csv --out $RM
  [ -f $O/fitted/checkpoint.json ] || nice $T tune --data $D --patient "$name" --config runs/cfg/equiv.toml --prior $P --reward-model $RM \
    --seed "$S" --lambda 1 --starts fitted --fixed-lambdas 1,2,3,4,5 --out $O
  [ -f $O/curve/curve.md ] || nice $T lambda-curve --data $D --patient "$name" --policy $O/fitted --pid-target 100 --points 6 --out $O/curve
  [ -f $O/members/evaluation.md ] || nice $T evaluate --data $D --patient "$name" --policy checkpoint:$O/fixed-1 --policy checkpoint:$O/fixed-2 --policy checkpoint:$O/fixed-3 --policy checkpoint:$O/fixed-4 --policy checkpoint:$O/fixed-5 --out $O/members
done
