# Sourced by run2.sh and run3.sh: the paper-preset adult#003 artefacts of the BG-target
# sweep's cache, and `tune REWARD_MODEL LAMBDAS FOLDER` for 30 epochs from critics $critics.
bin=${TRAINER:-target/release/trainer}
c=runs/bg-targets-paper/cache
data=$c/data-548712b884b52b6a; prior=$c/prior-08494cb8b01b9290
out=runs/critics-probe; mkdir -p $out
printf 'tune_critics = "%s"\n' "$critics" > $out/$critics.toml
tune() { # reward model, λ list, folder
  [ -e $3/done ] && return
  RAYON_NUM_THREADS=2 nice -n 5 $bin tune --data $data --patient adult#003 --config $out/$critics.toml --prior $prior \
    --reward-model $c/$1 --lambda $2 --epochs 30 --out $3 2> $3.log && touch $3/done
}
