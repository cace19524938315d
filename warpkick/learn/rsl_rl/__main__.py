"""Train a warpkick stage with rsl_rl's OnPolicyRunner (rsl-rl-lib 5.5.1), then convert its last
checkpoint for warpkick.

    python -m warpkick.learn.rsl_rl --stage chase --device cpu --iterations 100 --runner.run-name mine

The options are warpkick's (`python -m warpkick.learn --help`): the stage's env, its PPO settings
(mapped onto rsl_rl's by `settings.train_cfg`) and the runner's iterations, rollout length, save
interval and run folder. rsl_rl writes its `model_<it>.pt` files and TensorBoard events into
`runner.log_dir/<run name>` (never an existing folder); `checkpoint.pt` beside them is the last one
converted (`convert.to_warpkick`), which `python -m warpkick.eval --checkpoint` reads. `--init CKPT`
starts from a warpkick checkpoint as the stage's warm start does (`convert.warm_start`: the weights, the
std as `warm_start.std_scale` / `std_min` set it, the checkpoint's rate), except a critic warm-up, which
rsl_rl's runner has not (refused: give `--warm-start.critic-warmup-iterations 0`). A stage of another
algorithm than PPO and a resume are refused.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from warpkick import quiet_warp


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    quiet_warp()
    from rsl_rl.runners import OnPolicyRunner

    from warpkick.learn.__main__ import parse_config
    from warpkick.learn.rsl_rl.convert import to_warpkick, warm_start
    from warpkick.learn.rsl_rl.settings import train_cfg
    from warpkick.learn.rsl_rl.vec_env import StrikerVecEnv

    try:
        cfg = parse_config(argv)
        r = cfg.runner
        if r.resume:
            raise ValueError("rsl_rl's runner starts fresh or from --init here: leave out --resume")
        if r.init and cfg.warm_start.critic_warmup_iterations:
            raise ValueError("rsl_rl's runner has no critic warm-up: give --warm-start.critic-warmup-iterations 0 "
                             "(and --ppo.critic-learning-rate 0), the kick stage's `inherited` warm start")
        settings = train_cfg(cfg)
        run_dir = Path(r.log_dir) / (r.run_name or f"{cfg.stage}-rsl_rl-{time.strftime('%Y%m%d-%H%M%S')}")
        if run_dir.exists():
            raise ValueError(f"{run_dir} exists; give another --runner.run-name (nothing is overwritten)")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    env = StrikerVecEnv(cfg)
    runner = OnPolicyRunner(env, settings, log_dir=str(run_dir), device=str(env.device))
    if r.init:
        rate = warm_start(runner.alg, r.init, cfg)
        print(f"[rsl_rl] warm start from {r.init}: its weights and normalizer, learning rate {rate:.3g}")
    start = time.time()
    runner.learn(num_learning_iterations=r.iterations)
    last = run_dir / f"model_{runner.current_learning_iteration}.pt"
    steps = r.iterations * r.steps_per_env * env.num_envs
    out = to_warpkick(last, cfg, run_dir / "checkpoint.pt", env_steps=steps, wall_time_s=time.time() - start,
                      device=str(env.device))
    print(f"[rsl_rl] {steps} env steps in {time.time() - start:.0f} s; {last} converted to {out}: "
          f"python -m warpkick.eval --checkpoint {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
