#!/bin/bash
# The probes' reward models (formerly results/probe-models.sh): adult#003's target-T reward
# model trained as the BG-target sweep trains it (10,000 labels, seed 0, the paper
# profile's reward-model config), its labels beside it in labels-targetT.csv; skipped where
# FOLDER/done exists (delete the folder after changing its inputs). The probes train their
# own models rather than naming the sweep cache's: the cache holds SPEC's demonstrator's
# adult#003 models too, under keys that do not say which data they are for.
#
# Sourced by scripts/probes/critics-probe.sh and scripts/probes/reward-norm-probe.sh, after
# they set $bin (the trainer) and $data (adult#003 on the paper preset's seed-0 data, the
# BG-target sweep's cache); they call `probe_reward_model FOLDER T` and write the models
# under runs/critics-probe/ and runs/reward-norm-probe/ (not committed; the results they
# feed are in results/critics-probe/ and results/reward-norm-probe/).
#
# Usage, run on its own (from the repository root, after `cargo build --release`):
#   [TRAINER=target/release/trainer] [DATA=runs/bg-targets-paper/cache/data-548712b884b52b6a] \
#     scripts/probes/probe-reward-model.sh FOLDER T
#   FOLDER  where the reward model goes (its labels: FOLDER's parent/labels-targetT.csv)
#   T       the BG target of the labels' preference (`--preference targetT`), e.g. 100
# About 25 s a model (results/critics-probe/README.md).
probe_reward_model() { # folder, target
  local d=$1 t=$2 labels
  labels="$(dirname "$1")/labels-target$2.csv"
  [ -e "$d/done" ] && return
  # written under another name and moved into place, so an interrupted run leaves no half file
  [ -e "$labels" ] || { "$bin" label --data "$data" --patient adult#003 --preference "target$t" \
    --out "$labels.part" > /dev/null && mv "$labels.part" "$labels"; }
  RAYON_NUM_THREADS=1 "$bin" train-reward --data "$data" --patient adult#003 --profile paper --labels "$labels" \
    --out "$d" 2> "$d.log" && touch "$d/done"
}

if [ "${BASH_SOURCE[0]}" = "$0" ]; then # run, not sourced
  set -euo pipefail
  usage() { sed -n '2,/^[^#]/s/^# \{0,1\}//p' "$0"; }
  case "${1:-}" in -h | --help) usage; exit 0 ;; esac
  [ $# -eq 2 ] || { usage >&2; exit 2; }
  bin=${TRAINER:-target/release/trainer}
  data=${DATA:-runs/bg-targets-paper/cache/data-548712b884b52b6a}
  mkdir -p "$(dirname "$1")"
  probe_reward_model "$1" "$2"
fi
