# Sourced by run.sh, run2.sh, run3.sh and run4.sh: the paper-preset adult#003 data and
# π_priori of the BG-target sweep's cache, the reward models of the targets in $targets
# (default 100 120) in $out/rm-target<T> (trained here as the sweep trains them,
# results/probe-models.sh), and `tune REWARD_MODEL LAMBDAS FOLDER` for 30 epochs from
# critics $critics.
bin=${TRAINER:-target/release/trainer}
c=runs/bg-targets-paper/cache
data=$c/data-548712b884b52b6a; prior=$c/prior-08494cb8b01b9290
out=runs/critics-probe; mkdir -p $out
printf 'tune_critics = "%s"\n' "$critics" > $out/$critics.toml
. results/probe-models.sh
for t in ${targets:-100 120}; do
  probe_reward_model $out/rm-target$t $t
done
tune() { # reward model, λ list, folder
  [ -e $3/done ] && return
  RAYON_NUM_THREADS=2 nice -n 5 $bin tune --data $data --patient adult#003 --config $out/$critics.toml --prior $prior \
    --reward-model $1 --lambda $2 --epochs 30 --out $3 2> $3.log && touch $3/done
}
