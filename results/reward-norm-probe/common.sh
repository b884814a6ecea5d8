# Sourced by run.sh, run2.sh and run3.sh: adult#003 on the paper preset's seed-0 data (the BG-target
# sweep's cache), `run FOLDER COMMAND...` (skipped where FOLDER/done exists: delete the folder
# after changing its inputs), and the target-100 and target-180 reward models in
# $out/rm-target100 and $out/rm-target180, as the sweep trains them (10,000 labels, seed 0,
# the paper's reward-model config): trained here (results/probe-models.sh), not looked up in
# the cache, which holds SPEC's demonstrator's models for adult#003 as well.
bin=${TRAINER:-target/release/trainer}
c=runs/bg-targets-paper/cache
data=$c/data-548712b884b52b6a
out=runs/reward-norm-probe; mkdir -p $out
run() { # folder, command...
  local d=$1; shift
  [ -e $d/done ] && return
  RAYON_NUM_THREADS=1 "$bin" "$@" --out $d 2> $d.log && touch $d/done
}
. results/probe-models.sh
for t in 100 180; do
  probe_reward_model $out/rm-target$t $t
done
