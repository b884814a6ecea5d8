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
echo "$(cat "$here"/results.jsonl "$here"/high-lambda/results.jsonl 2>/dev/null | wc -l) of 165 rows; report in $here/report/report.md"
