#!/bin/bash
# Copies the sweep's rows here and regenerates the report from them
# (TRAINER=path picks the trainer binary; default target/release/trainer).
set -euo pipefail
cd "$(dirname "$0")/../.."
here=results/bg-targets-paper
sweep=runs/bg-targets-paper
. "$here/rows.sh"
keep_rows "$sweep/results.jsonl" "$here/results.jsonl"
dirs=("$here")
if [ -f runs/bg-targets-high-lambda-paper/results.jsonl ]; then
  mkdir -p "$here/high-lambda"
  keep_rows runs/bg-targets-high-lambda-paper/results.jsonl "$here/high-lambda/results.jsonl"
fi
[ -f "$here/high-lambda/results.jsonl" ] && dirs+=("$here/high-lambda")
"${TRAINER:-target/release/trainer}" sweep-report "${dirs[@]}" --out "$here/report" > /dev/null
report_into() { # sweep folder, results folder: its rows copied there, with a report of their own
  if [ -f "$1/results.jsonl" ]; then
    mkdir -p "$2"
    keep_rows "$1/results.jsonl" "$2/results.jsonl"
  fi
  # from the committed rows also where this checkout has not run the sweep
  [ -f "$2/results.jsonl" ] || return 0
  "${TRAINER:-target/release/trainer}" sweep-report "$2" --out "$2/report" > /dev/null
}
# the fresh-critics table apart: its λ rows are another tuning's
report_into runs/bg-targets-fresh-critics-paper "$here/fresh-critics"
# the common goals (same cache, same preset)
report_into runs/common-goals-paper results/common-goals-paper
# seeds 1–2 of both tables (issue 16, item 3c), apart from seed 0's
report_into runs/bg-targets-paper-seeds12 "$here/seeds-1-2"
report_into runs/common-goals-paper-seeds12 results/common-goals-paper/seeds-1-2
# all three seeds of both tables in one report each (the paper's protocol: medians over the
# three patients × seeds 0–2); partial until seeds 1–2 are in (their README says so)
three_seeds() { # results folder with seed 0's rows and seeds-1-2/: both in one report
  [ -f "$1/results.jsonl" ] && [ -f "$1/seeds-1-2/results.jsonl" ] || return 0
  "${TRAINER:-target/release/trainer}" sweep-report "$1" "$1/seeds-1-2" --out "$1/three-seeds/report" > /dev/null
}
three_seeds "$here"
three_seeds results/common-goals-paper
# issue 16, item 4: both tables on SPEC's demonstrator (adult#003, seed 0)
report_into runs/bg-targets-spec-paper results/bg-targets-spec
report_into runs/common-goals-spec-paper results/common-goals-spec
# item 3b at the medium profile: one folder per sweep
. "$here/queue.sh"
for name in "${medium_sweeps[@]}"; do
  report_into "runs/$name-medium" "results/$name-medium"
  # seeds 1–2 (item 3c) apart, and all three seeds in one report once any of them is in
  report_into "runs/$name-medium-seeds12" "results/$name-medium/seeds-1-2"
  three_seeds "results/$name-medium"
done
echo "$(cat "$here"/results.jsonl "$here"/high-lambda/results.jsonl 2>/dev/null | wc -l) of 165 SPEC-critics rows, $(cat "$here"/fresh-critics/results.jsonl 2>/dev/null | wc -l) of 93 fresh-critics rows, $(cat results/common-goals-paper/results.jsonl 2>/dev/null | wc -l) common-goals rows, $(cat results/bg-targets-spec/results.jsonl results/common-goals-spec/results.jsonl 2>/dev/null | wc -l) of 73 SPEC-demonstrator rows, seeds 1–2: $(cat "$here"/seeds-1-2/results.jsonl 2>/dev/null | wc -l) of 222 BG-target and $(cat results/common-goals-paper/seeds-1-2/results.jsonl 2>/dev/null | wc -l) of 216 common-goals rows; reports in $here/report/report.md and $here/fresh-critics/report/report.md"
