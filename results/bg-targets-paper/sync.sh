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
"${TRAINER:-target/release/trainer}" sweep-report "$here" --out "$here/report" > /dev/null
echo "$(wc -l < "$here/results.jsonl") of 111 rows; report in $here/report/report.md"
