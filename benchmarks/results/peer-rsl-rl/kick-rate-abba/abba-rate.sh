#!/usr/bin/env bash
# env steps/s of both runners on the kick stage, ABBA-alternated (drift cancels), 20 iterations each
cd /work/main && . .venv/bin/activate
COMMON="--device cpu --nworld 512 --sim.dt 0.005 --sim.substeps 4 --control.delay-substeps 0 3 --runner.log-dir runs/peer/abba --runner.seed 0 --max-minutes 60"
KICK="--init checkpoints/chase/checkpoint.pt --warm-start.critic-warmup-iterations 0 --ppo.critic-learning-rate 0 --warm-start.std-scale.legs 1 --ppo.desired-kl 0.01"
i=0
for who in ours rsl_rl rsl_rl ours ours rsl_rl rsl_rl ours; do
  i=$((i+1)); mod=warpkick.learn; [ $who = rsl_rl ] && mod=warpkick.learn.rsl_rl
  echo "=== $i $who $(date +%T)"
  python -m $mod --stage kick $COMMON $KICK --iterations 20 --runner.run-name $i-$who > runs/peer/abba-$i.log 2>&1
done
echo "=== done $(date +%T)"
