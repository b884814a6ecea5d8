#!/bin/bash
# How this folder's records were made (run from the repository root after
# `cargo build --release`): 40 days of adult#003 under the PID demonstrator of SPEC §1–2,
# exported as a Nightscout site holds a real upload (CGM every 5 minutes, whole mg/dL, doses
# in 0.05 U steps), and 2,000 labels of the target-120 preference drawn on the dataset built
# from the export — standing for what a patient sketches on the sketch page (same file
# format: rows with UTC times).
set -euo pipefail
here=examples/own-records
tmp=$(mktemp -d)
target/release/sim-server generate --patients adult#003 --samples 19200 --seed 11 --out "$tmp/gen"
target/release/sim-server export-nightscout --data "$tmp/gen" --out "$here" --every 5 --round
target/release/trainer dataset --nightscout "$here/entries.json" --treatments "$here/treatments.json" \
  --profile "$here/profile.json" --weight-kg 81.631 --patient adult#003 --out "$tmp/dataset"
target/release/trainer label --data "$tmp/dataset" --patient adult#003 --preference target120 \
  --labels 2000 --seed 3 --out "$here/labels.csv"
chmod 644 "$here"/*.json "$here/labels.csv"
rm -rf "$tmp"
