#!/usr/bin/env bash
# env steps/s of both runners on the kick stage, interleaved (ours, rsl_rl, ours, rsl_rl), 30 iterations each
cd /work/main && . .venv/bin/activate
COMMON="--device cpu --nworld 512 --sim.dt 0.005 --sim.substeps 4 --control.delay-substeps 0 3 --runner.log-dir runs/peer/rate --runner.seed 0 --max-minutes 60"
KICK="--init checkpoints/chase/checkpoint.pt --warm-start.critic-warmup-iterations 0 --ppo.critic-learning-rate 0 --warm-start.std-scale.legs 1 --ppo.desired-kl 0.01"
for round in 1 2; do for who in ours rsl_rl; do
  mod=warpkick.learn; [ $who = rsl_rl ] && mod=warpkick.learn.rsl_rl
  echo "=== $who $round $(date +%T)"
  python -m $mod --stage kick $COMMON $KICK --iterations 30 --runner.run-name kick-$who-$round > runs/peer/rate-$who-$round.log 2>&1
done; done
echo "=== done $(date +%T)"
