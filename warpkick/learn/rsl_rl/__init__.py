"""warpkick's env under rsl_rl (rsl-rl-lib 5.5.1, `pip install -e ".[rsl_rl]"`): the route a user with
their own rsl_rl setup (algorithms, logging, distillation) takes to train a warpkick stage.

- `vec_env.StrikerVecEnv`: rsl_rl's `VecEnv` over `StrikerEnv` for any stage's env. Its observations
  are a TensorDict of the env's groups (`teacher`, the privileged state; `student`, one noisy frame;
  `history`, the student's 50 x 84 frames flattened, where the stage builds it), its extras carry
  `time_outs` (rsl_rl bootstraps on them) and the finished episodes' means under `log`.
- `settings.train_cfg`: a stage's PPO settings as rsl_rl's train config (the same networks, rates, KL
  rule, epochs, minibatches, rollout length and observation groups).
- `convert.to_warpkick`: an rsl_rl checkpoint (`model_<it>.pt`) as a warpkick checkpoint that
  `warpkick.eval`, `warpkick.play` and `python -m warpkick.learn.policy export` read.
- `python -m warpkick.learn.rsl_rl --stage chase ...`: trains a stage with rsl_rl's `OnPolicyRunner`
  (warpkick's options for the env and the PPO settings) and converts its last checkpoint.
"""
