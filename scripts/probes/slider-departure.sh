#!/usr/bin/env bash
# The slider issue's item 1: how far one λ moves the slider policy from π_priori, over the
# dataset's states, across preferences (target 100, target 180, TIR 2), the three median
# patients, critic starts (fitted: the default; π_priori's; fresh) and tuning lengths (40,
# 150 epochs: the 40-epoch checkpoint is a snapshot of the 150-epoch run, the same networks
# as a 40-epoch run). Paper preset, seed 0; π_priori and the reward models at the medium
# profile (80 epochs; ≤ 500). Work in runs/slider-departure (not committed); the table is
# written to results/slider-departure/departure.md.
#   [PATIENTS="adult#003 …"] scripts/probes/slider-departure.sh   (after a release build; resumable;
# formerly results/slider-departure/run.sh)
set -euo pipefail
case "${1:-}" in -h | --help) sed -n '2,/^[^#]/s/^# \{0,1\}//p' "$0"; exit 0 ;; esac
cd "$(dirname "$0")/../.."
T=${CARGO_TARGET_DIR:-${TMPDIR:-/tmp}/paint-rs-target}/release
W=runs/slider-departure
OUT=results/slider-departure/departure.md
mkdir -p "$W"
# the medium profile as the committed table ran: before the high guard (docs/decisions/0044-the-high-guard.md)
mkdir -p "$W" && printf 'profile = "medium"\n[slider]\nhigh_guard_mg_dl = "off"\n' > "$W/unguarded.toml"
for patient in ${PATIENTS:-adult#003 adolescent#006 child#004}; do
  p=${patient/\#/_}
  D=$W/$p/data
  [ -f "$D/dataset.json" ] || nice "$T/sim-server" generate --patients "$patient" --samples 100000 --seed 0 --sim-preset paper --out "$D" --force
  [ -f "$W/$p/prior/checkpoint.json" ] || nice "$T/trainer" train-prior --data "$D" --patient "$patient" --profile medium --out "$W/$p/prior"
  for pref in target100 target180 tir2; do
    R=$W/$p/$pref
    mkdir -p "$R"
    [ -f "$R/labels.csv" ] || nice "$T/trainer" label --data "$D" --patient "$patient" --preference "$pref" --out "$R/labels.csv"
    [ -f "$R/reward-model/reward_model.json" ] || nice "$T/trainer" train-reward --data "$D" --patient "$patient" --profile medium --labels "$R/labels.csv" --out "$R/reward-model"
    [ -f "$R/tuned/prior/checkpoint.json" ] || nice "$T/trainer" tune --data "$D" --patient "$patient" --config "$W/unguarded.toml" \
      --prior "$W/$p/prior" --reward-model "$R/reward-model" --lambda 1 --starts fitted,prior,fresh --snapshots 40 --epochs 150 --out "$R/tuned"
    if [ ! -f "$R/departure.md" ]; then {
      echo "## $patient, $pref"
      echo
      nice "$T/trainer" departure --data "$D" --patient "$patient" --prior "$W/$p/prior" --lambda 1,2.5,5 \
        "$R/tuned/fitted/epoch-40" "$R/tuned/fitted" "$R/tuned/prior/epoch-40" "$R/tuned/prior" "$R/tuned/fresh/epoch-40" "$R/tuned/fresh"
      echo
    } > "$R/departure.md.part" && mv "$R/departure.md.part" "$R/departure.md"; fi
  done
done
# the table: every (patient, preference) measured so far
{
  echo "# Departure from π_priori at one λ (the slider, paper preset, seed 0)"
  echo
  echo "\`scripts/probes/slider-departure.sh\` on $(git rev-parse --short HEAD) ($(date -u +%F)). Rows: fitted (the default),"
  echo "π_priori's and fresh critic starts, each after 40 and 150 tuning epochs; mean and largest"
  echo "|π − π_priori| over the dataset's 100,000 states, normalised action units (1 = half the range)."
  echo
  for patient in adolescent#006 adult#003 child#004; do
    for pref in target100 target180 tir2; do
      f=$W/${patient/\#/_}/$pref/departure.md
      if [ -f "$f" ]; then sed "s|$W/||g" "$f"; fi
    done
  done
} > "$OUT"
# the spread at each λ: largest over smallest mean departure, per patient (the issue's
# dimensions: preferences, critic starts, tuning lengths) and across everything above
for l in 1 2.5 5; do
  for who in adolescent_006 adult_003 child_004 ""; do
    awk -F'|' -v l="$l" -v who="$who" '$3 ~ "^ *"l" *$" && $4 ~ /yes/ && index($2, who) { v = $6 + 0; if (min == "" || v < min) min = v; if (v > max) max = v; n++ }
      END { if (n) printf "λ = %s, %s: mean departure %.4f … %.4f units over %d policies, ratio %.2f\n\n", l, (who == "" ? "every patient" : who), min, max, n, max / min }' "$OUT"
  done >> "$OUT.spread"
done
cat "$OUT.spread" >> "$OUT" && rm "$OUT.spread"
