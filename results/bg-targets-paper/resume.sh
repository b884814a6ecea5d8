#!/bin/bash
# Runs (or resumes) the paper's BG-target table at the paper profile (300 π_priori epochs,
# 150 tuning epochs, λ ∈ {0, 0.5, 1, 2.5, 5}) for seed 0 of the three median patients, on
# the paper's demonstrator (sweeps/bg-targets.toml), and the sweeps queued after it (below;
# seeds 1–2 among them). The sweep folder is runs/bg-targets-paper;
# this folder keeps what a later session needs to go on: the rows (results.jsonl), which
# `sync.sh` copies back here with the report. Training state (priors, reward models, a job's
# resume state) stays in the ignored runs/ folder: on a fresh checkout a lost one is trained
# again. Runs under nice, from a copy of the release binary (a
# rebuild of target/ must not change a running sweep).
set -euo pipefail
cd "$(dirname "$0")/../.."
here=results/bg-targets-paper
sweep=runs/bg-targets-paper
mkdir -p "$sweep/cache"
. "$here/rows.sh"
# the committed rows the sweep folder lacks (all of them on a fresh checkout): not rerun
add_missing_rows "$here/results.jsonl" "$sweep/results.jsonl"
cargo build --release
rev="$(git rev-parse --short=12 HEAD)$(git diff --quiet HEAD -- ipc-types sim-server controller trainer Cargo.toml Cargo.lock || echo +dirty)"
bin="${TMPDIR:-/tmp}/paint-rs-bin/trainer-$rev"
mkdir -p "$(dirname "$bin")"
# a copy under a temporary name moved into place: a sweep may be running the old copy
cp target/release/trainer "$bin.new.$$" && mv -f "$bin.new.$$" "$bin"
# beside it, one worker each on the same cache (priors, reward models; the cache lock makes
# one wait for a model the other is training). The main chain: this table, then issue 16's
# item 4 on SPEC's demonstrator (sweeps/bg-targets-spec.toml and common-goals-spec.toml,
# adult#003 seed 0; rows in results/bg-targets-spec/ and results/common-goals-spec/), then
# the table with fresh tuning critics (sweeps/bg-targets-fresh-critics.toml,
# docs/decisions/0029-the-tunings-critics.md), which since 2026-12-21 waits behind seeds 1–2
# of this table (issue 16, item 3c: the paper's protocol is three seeds). The side chain: the paper's common goals (sweeps/common-goals.toml,
# rows in results/common-goals-paper/); then issue 16's item 3b at the `medium` profile (80
# π_priori and 40 tuning epochs, the paper's reward model): both case studies, the three
# robustness curves (both case studies again at λ = 25 and 100 after the second) and the nine strategies (rows in results/<name>-medium/); then the
# larger λ (sweeps/bg-targets-high-lambda.toml), which waits behind seeds 1–2 of the common
# goals and, since 2026-12-21, behind seeds 1–2 of this table too: after its common goals the
# side chain joins the main chain's folder for them (the pool's job claims let two sweep
# processes share a folder, each job running in one of them). Both chains end with seeds 1–2
# of the item-3b sweeps (`medium_seeds12`, since 2026-12-23), sharing their folders. Seeds 1–2 (issue 16, item 3c) run in folders of their own (rows in $here/seeds-1-2/
# and results/common-goals-paper/seeds-1-2/), so the seed-0 reports stay seed 0's until all
# three seeds are in. A job in flight at a stop goes on from its
# training state (docs/GUIDE.md, "Sweeps").
side() { # sweep file, folder, saved rows[, profile[, seeds]]
  mkdir -p "$2"
  [ -e "$2/cache" ] || ln -s "$(pwd)/$sweep/cache" "$2/cache"
  add_missing_rows "$3" "$2/results.jsonl"
  RAYON_NUM_THREADS=1 nice -n 19 "$bin" sweep "$1" --profile "${4:-paper}" --seeds "${5:-0}" --workers 1 --out "$2"
}
. "$here/queue.sh"
medium() { # the item-3b sweeps, one after the other
  for name in "${medium_sweeps[@]}"; do
    side "sweeps/$name.toml" "runs/$name-medium" "results/$name-medium/results.jsonl" medium || return
  done
}
# seeds 1–2 of the item-3b sweeps (item 3c), where both chains end: they run the same list in
# the same order on the same folders, each job in one of them (the pool's job claims), with
# rows in results/<name>-medium/seeds-1-2/, apart from seed 0's
medium_seeds12() {
  for name in "${medium_sweeps[@]}"; do
    side "sweeps/$name.toml" "runs/$name-medium-seeds12" "results/$name-medium/seeds-1-2/results.jsonl" medium 1,2 || return
  done
}
(RAYON_NUM_THREADS=1 nice -n 19 "$bin" sweep sweeps/bg-targets.toml --profile paper --seeds 0 --workers 1 --out "$sweep" &&
  side sweeps/bg-targets-spec.toml runs/bg-targets-spec-paper results/bg-targets-spec/results.jsonl &&
  side sweeps/common-goals-spec.toml runs/common-goals-spec-paper results/common-goals-spec/results.jsonl &&
  side sweeps/bg-targets.toml runs/bg-targets-paper-seeds12 "$here/seeds-1-2/results.jsonl" paper 1,2 &&
  side sweeps/bg-targets-fresh-critics.toml runs/bg-targets-fresh-critics-paper "$here/fresh-critics/results.jsonl" &&
  medium_seeds12) &
main_pid=$!
(side sweeps/common-goals.toml runs/common-goals-paper results/common-goals-paper/results.jsonl &&
  medium &&
  side sweeps/common-goals.toml runs/common-goals-paper-seeds12 results/common-goals-paper/seeds-1-2/results.jsonl paper 1,2 &&
  side sweeps/bg-targets.toml runs/bg-targets-paper-seeds12 "$here/seeds-1-2/results.jsonl" paper 1,2 &&
  side sweeps/bg-targets-high-lambda.toml runs/bg-targets-high-lambda-paper "$here/high-lambda/results.jsonl" &&
  medium_seeds12) &
side_pid=$!
status=0
wait "$main_pid" || status=$?
wait "$side_pid" || status=$?
exit "$status"
