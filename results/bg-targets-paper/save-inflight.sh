#!/bin/bash
# Keeps the jobs in flight for the next session: runs/ is not committed, and a session may
# start on a fresh checkout. Copies every sweep's training states (runs/*/trials/*-tune.resume
# and runs/*/cache/prior-*.resume, saved every two minutes of training) and the shared
# cache's finished reward models into inflight/, which resume.sh puts back. A state is
# taken up only where its fingerprint (training code, data, reward model, starting
# networks) matches, so a stale one means a retrained job, never a wrong one. The sweeps'
# trial processes are paused while the states are copied (a state written halfway through a
# copy would not pass its digest check).
set -euo pipefail
cd "$(dirname "$0")/../.."
out=results/bg-targets-paper/inflight
. results/bg-targets-paper/rows.sh
pids="$(pgrep -f 'paint-rs-bin/trainer-.* trial' || true)"
if [ -n "$pids" ]; then
  # the trap first: a trial that ends between pgrep and kill makes kill fail, and the
  # others must not stay stopped
  # shellcheck disable=SC2086
  trap 'kill -CONT $pids 2>/dev/null || true' EXIT
  # shellcheck disable=SC2086
  kill -STOP $pids 2>/dev/null || true
fi
rm -rf "$out.new"
mkdir -p "$out.new/cache"
for s in runs/*/trials/*-tune.resume; do
  [ -d "$s" ] || continue
  # a state is named by its job's first unfinished trial: once that trial has a row the job
  # is done, and its state is one resume.sh put back for a job that then finished (on
  # another machine, or before its state was cleared); not carried on
  sweep_dir="$(dirname "$(dirname "$s")")"
  id="$(basename "$s" -tune.resume)"
  if has_row "$sweep_dir/results.jsonl" "$id"; then
    echo "skipping $s: trial $id has a row (its job is done)" >&2
    continue
  fi
  dir="$out.new/trials/$(basename "$sweep_dir")"
  mkdir -p "$dir"
  cp -r "$s" "$dir/"
done
# finished reward models, π_priori states, and finished priors that sync.sh has not yet
# copied to priors/ (without them a fresh checkout trains the prior again first)
for r in runs/bg-targets-paper/cache/reward-* runs/bg-targets-paper/cache/prior-*; do
  [ -d "$r" ] || continue
  case "$r" in
    *.resume) ;;
    */prior-*) [ -e "$r/.done" ] && [ ! -e "results/bg-targets-paper/priors/$(basename "$r")" ] || continue ;;
    *) [ -e "$r/.done" ] || continue ;;
  esac
  cp -r "$r" "$out.new/cache/"
done
rm -rf "$out"
mv "$out.new" "$out"
echo "$(find "$out/trials" -maxdepth 2 -name '*-tune.resume' 2>/dev/null | wc -l) tuning states, $(find "$out/cache" -maxdepth 1 -name 'reward-*' | wc -l) reward models, $(find "$out/cache" -maxdepth 1 -name 'prior-*.resume' | wc -l) π_priori states, $(find "$out/cache" -maxdepth 1 -name 'prior-*' ! -name '*.resume' | wc -l) priors in $out ($(du -sh "$out" | cut -f1))"
