#!/bin/bash
# Copies the sweep's rows and trained priors here and regenerates the report from them
# (TRAINER=path picks the trainer binary; default target/release/trainer).
set -euo pipefail
cd "$(dirname "$0")/../.."
here=results/bg-targets-paper
sweep=runs/bg-targets-paper
cp "$sweep/results.jsonl" "$here/results.jsonl"
mkdir -p "$here/priors"
for p in "$sweep"/cache/prior-*; do
  [ -d "$p" ] && [ -e "$p/.done" ] && rm -rf "$here/priors/$(basename "$p")" && cp -r "$p" "$here/priors/"
done
dirs=("$here")
if [ -f runs/bg-targets-high-lambda-paper/results.jsonl ]; then
  mkdir -p "$here/high-lambda"
  cp runs/bg-targets-high-lambda-paper/results.jsonl "$here/high-lambda/results.jsonl"
fi
[ -f "$here/high-lambda/results.jsonl" ] && dirs+=("$here/high-lambda")
"${TRAINER:-target/release/trainer}" sweep-report "${dirs[@]}" --out "$here/report" > /dev/null
# the fresh-critics table has a report of its own: its λ rows are another tuning's
if [ -f runs/bg-targets-fresh-critics-paper/results.jsonl ]; then
  mkdir -p "$here/fresh-critics"
  cp runs/bg-targets-fresh-critics-paper/results.jsonl "$here/fresh-critics/results.jsonl"
  "${TRAINER:-target/release/trainer}" sweep-report "$here/fresh-critics" --out "$here/fresh-critics/report" > /dev/null
fi
# the common goals (same cache, same preset) have their own folder
if [ -f runs/common-goals-paper/results.jsonl ]; then
  cg=results/common-goals-paper
  mkdir -p "$cg"
  cp runs/common-goals-paper/results.jsonl "$cg/results.jsonl"
  "${TRAINER:-target/release/trainer}" sweep-report "$cg" --out "$cg/report" > /dev/null
fi
# item 3b at the medium profile: one folder per sweep
for name in case-meal case-compression robustness-labels robustness-negated robustness-noise strategies; do
  [ -f "runs/$name-medium/results.jsonl" ] || continue
  mkdir -p "results/$name-medium"
  cp "runs/$name-medium/results.jsonl" "results/$name-medium/results.jsonl"
  "${TRAINER:-target/release/trainer}" sweep-report "results/$name-medium" --out "results/$name-medium/report" > /dev/null
done
echo "$(cat "$here"/results.jsonl "$here"/high-lambda/results.jsonl 2>/dev/null | wc -l) of 165 SPEC-critics rows, $(cat "$here"/fresh-critics/results.jsonl 2>/dev/null | wc -l) of 93 fresh-critics rows, $(cat results/common-goals-paper/results.jsonl 2>/dev/null | wc -l) common-goals rows; reports in $here/report/report.md and $here/fresh-critics/report/report.md"
