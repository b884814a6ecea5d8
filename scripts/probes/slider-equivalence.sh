#!/usr/bin/env bash
# The slider's conditioned actor against members tuned for one λ each (issue 38, item 3),
# on the departure table's data, π_priori (80 epochs) and target-100 reward models
# (scripts/probes/slider-departure.sh makes them in runs/slider-departure/): one ensemble of
# the conditioned actor and five members (λ = 1 … 5, `--fixed-lambdas`), 150 tuning
# epochs (runs/cfg/equiv.toml: profile = "quick", prior_epochs = 80, tune_epochs = 150,
# [slider]), then the conditioned actor's 6-point λ-curve beside the PID at 100 and the
# five members' evaluations, all on the same 5 ten-day episodes. Work in runs/equiv-<p>/;
# the tables are copied by hand to results/slider-equivalence/<p>/. Resumable.
#   [TRAINER=…] [PATIENTS="adolescent_006 child_004"] scripts/probes/slider-equivalence.sh
# (from the repository root, after `cargo build --release`; about 50 minutes a patient on
# 2 cores beside a sweep)
set -euo pipefail
cd "$(dirname "$0")/../.."
T=${TRAINER:-target/release/trainer}
W=runs/slider-departure
mkdir -p runs/cfg
[ -f runs/cfg/equiv.toml ] || printf 'profile = "quick"\nprior_epochs = 80\ntune_epochs = 150\n[slider]\n' > runs/cfg/equiv.toml
for p in ${PATIENTS:-adolescent_006 child_004}; do
  name=${p/_/#}
  D=$W/$p/data P=$W/$p/prior RM=$W/$p/target100/reward-model O=runs/equiv-$p
  [ -f $O/fitted/checkpoint.json ] || nice $T tune --data $D --patient "$name" --config runs/cfg/equiv.toml --prior $P --reward-model $RM \
    --lambda 1 --starts fitted --fixed-lambdas 1,2,3,4,5 --out $O
  [ -f $O/curve/curve.md ] || nice $T lambda-curve --data $D --patient "$name" --policy $O/fitted --pid-target 100 --points 6 --out $O/curve
  [ -f $O/members/evaluation.md ] || nice $T evaluate --data $D --patient "$name" --policy checkpoint:$O/fixed-1 --policy checkpoint:$O/fixed-2 --policy checkpoint:$O/fixed-3 --policy checkpoint:$O/fixed-4 --policy checkpoint:$O/fixed-5 --out $O/members
done
