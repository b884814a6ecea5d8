# Sourced by the probe scripts (results/critics-probe/, results/reward-norm-probe/), after
# they set $bin (the trainer) and $data (adult#003 on the paper preset's seed-0 data, the
# BG-target sweep's cache). `probe_reward_model FOLDER T` trains adult#003's target-T reward
# model into FOLDER as the sweep trains it (10,000 labels, seed 0, the paper profile's
# reward-model config), its labels beside it in labels-targetT.csv; skipped where
# FOLDER/done exists (delete the folder after changing its inputs). The probes train their
# own models rather than naming the sweep cache's: the cache holds SPEC's demonstrator's
# adult#003 models too, under keys that do not say which data they are for.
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
