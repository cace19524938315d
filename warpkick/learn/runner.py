"""The on-policy runner: rollouts on the device, PPO updates, logs, checkpoints, resume, time budget.

One iteration = `steps_per_env` env steps of every world (no host copies inside), one PPO update,
then one small read of the episode statistics. Logs go to TensorBoard and to `metrics.jsonl` in the
run folder; `checkpoint.pt` there is rewritten atomically every `save_interval` iterations, at the end
and when the wall-clock budget runs out, so `--runner.resume runs/<run>/checkpoint.pt` always works.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import threading
import time
from pathlib import Path

import torch
from torch import nn

from warpkick.config import StageConfig, validate
from warpkick.learn.checkpoint import (
    check_compatible,
    current_commit,
    hardware_name,
    load_checkpoint,
    save_checkpoint,
)
from warpkick.learn.modules import ActorCritic, EmpiricalNormalization
from warpkick.learn.ppo import PPO
from warpkick.learn.storage import RolloutStorage
from warpkick.sim.env import StrikerEnv

# which stage may warm-start which
INIT_FROM = {"chase": ("chase",), "kick": ("chase", "kick")}


class Stopped(Exception):
    """SIGTERM (a scheduler's preemption, `timeout`) arrived: stop the loop and save, as for Ctrl-C."""


@contextlib.contextmanager
def stop_on_sigterm():
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        raise Stopped

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def build_policy(cfg: StageConfig, num_obs: int, num_actions: int) -> tuple[ActorCritic, nn.Module]:
    policy = ActorCritic(num_obs, num_obs, num_actions, cfg.ppo.actor_hidden, cfg.ppo.critic_hidden,
                         cfg.ppo.init_noise_std)
    normalizer = EmpiricalNormalization(num_obs) if cfg.ppo.normalize_observations else nn.Identity()
    return policy, normalizer


def format_duration(seconds: float) -> str:
    seconds = int(max(seconds, 0))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


def seconds_per_iteration(elapsed_s: float, first_iteration_s: float, done: int) -> float:
    """A session's time per iteration for the ETA and the budget, leaving out its first iteration once
    there are others: that one compiles kernels and captures graphs (over a minute on a cold GPU host),
    and projecting it stopped a 3-minute budget after one iteration."""
    return elapsed_s if done <= 1 else (elapsed_s - first_iteration_s) / (done - 1)


class Runner:
    def __init__(self, cfg: StageConfig, run_dir: str | Path | None = None):
        validate(cfg)
        self.cfg = cfg
        torch.manual_seed(cfg.runner.seed)
        self.env = StrikerEnv(cfg)
        self.device = self.env.torch_device
        self.policy, self.normalizer = build_policy(cfg, self.env.num_obs, self.env.num_actions)
        self.policy.to(self.device)
        self.normalizer.to(self.device)
        self.storage = RolloutStorage(cfg.runner.steps_per_env, self.env.nworld, self.env.num_obs,
                                      self.env.num_critic_obs, self.env.num_actions, self.device)
        self.ppo = PPO(self.policy, cfg.ppo, self.storage)
        self.iteration = 0
        self.env_steps = 0
        self.wall_time_s = 0.0
        self.run_dir = Path(run_dir) if run_dir else self._default_run_dir()
        self.shapes = {"num_obs": self.env.num_obs, "num_critic_obs": self.env.num_critic_obs,
                       "num_actions": self.env.num_actions}
        if cfg.runner.resume and cfg.runner.init:
            raise ValueError("give either --runner.resume (continue a run) or --runner.init (warm start), not both")
        if cfg.runner.resume:
            self._resume(cfg.runner.resume)
        elif cfg.runner.init:
            self._init_from(cfg.runner.init)
        self.writer = None

    def _default_run_dir(self) -> Path:
        name = self.cfg.runner.run_name or f"{self.cfg.stage}-{time.strftime('%Y%m%d-%H%M%S')}"
        return Path(self.cfg.runner.log_dir) / name

    # --- checkpoints -----------------------------------------------------------------------------

    def _resume(self, path: str) -> None:
        ckpt = load_checkpoint(path, self.device)
        check_compatible(ckpt, path, stages=(self.cfg.stage,), purpose=f"resuming {self.cfg.stage!r}",
                         shapes=self.shapes)
        self.policy.load_state_dict(ckpt["policy"])
        self.normalizer.load_state_dict(ckpt["normalizer"])
        self.ppo.optimizer.load_state_dict(ckpt["optimizer"])
        self.ppo.set_learning_rate(ckpt["learning_rate"])
        self.iteration = ckpt["iteration"]
        self.env_steps = ckpt["env_steps"]
        self.wall_time_s = ckpt["wall_time_s"]
        if not self.cfg.runner.run_name:
            self.run_dir = Path(path).resolve().parent
        if self.iteration >= self.cfg.runner.iterations:
            raise ValueError(f"{path} is at iteration {self.iteration}; raise --runner.iterations above it to continue")

    def _init_from(self, path: str) -> None:
        ckpt = load_checkpoint(path, self.device)
        check_compatible(ckpt, path, stages=INIT_FROM[self.cfg.stage], purpose=f"warm-starting {self.cfg.stage!r}",
                         shapes=self.shapes)
        self.policy.load_state_dict(ckpt["policy"])
        self.normalizer.load_state_dict(ckpt["normalizer"])
        # continue from the adapted learning rate: the default 1e-3 would take a few large steps
        # before the KL rule brings it down, enough to unlearn the gait that is being warm-started
        self.ppo.set_learning_rate(ckpt["learning_rate"])

    def checkpoint_payload(self) -> dict:
        return {
            "stage": self.cfg.stage,
            "config": self.cfg.to_dict(),
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "wall_time_s": self.wall_time_s,
            "commit": current_commit(),
            "device": hardware_name(self.device),
            "shapes": self.shapes,
            "policy": self.policy.state_dict(),
            "normalizer": self.normalizer.state_dict(),
            "optimizer": self.ppo.optimizer.state_dict(),
            "learning_rate": self.ppo.learning_rate,
        }

    def save(self) -> Path:
        path = self.run_dir / "checkpoint.pt"
        save_checkpoint(path, self.checkpoint_payload())
        return path

    # --- training --------------------------------------------------------------------------------

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def rollout(self, obs: torch.Tensor) -> torch.Tensor:
        env, ppo = self.env, self.ppo
        self.normalizer.train()
        with torch.no_grad():
            for _ in range(self.cfg.runner.steps_per_env):
                nobs = self.normalizer(obs)
                actions = ppo.act(nobs, nobs)
                obs, reward, done, time_out = env.step(actions)
                ppo.process_env_step(reward, done, time_out)
            self.normalizer.eval()
            last = self.normalizer(obs)
            ppo.compute_returns(last)
        return obs

    def learn(self) -> Path:
        cfg = self.cfg
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / "config.json").write_text(cfg.to_json())
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(str(self.run_dir))
        metrics_file = (self.run_dir / "metrics.jsonl").open("a")
        budget_s = cfg.runner.max_minutes * 60.0
        start_iteration, session_start, first_iteration_s = self.iteration, time.time(), 0.0
        steps_per_iteration = cfg.runner.steps_per_env * self.env.nworld
        print(f"[{cfg.stage}] {self.env.nworld} worlds on {self.env.device}, {steps_per_iteration} steps/iteration, "
              f"iterations {self.iteration}->{cfg.runner.iterations}, run dir {self.run_dir}", flush=True)
        obs = self.env.reset()
        path = self.run_dir / "checkpoint.pt"
        with stop_on_sigterm():
            try:
                while self.iteration < cfg.runner.iterations:
                    t0 = time.time()
                    obs = self.rollout(obs)
                    mean_reward = float(self.storage.rewards.mean())
                    self._sync()
                    t1 = time.time()
                    update = self.ppo.update()
                    self._sync()
                    t2 = time.time()
                    self.iteration += 1
                    self.env_steps += steps_per_iteration
                    self.wall_time_s += t2 - t0
                    stats = self.env.episode_statistics()
                    row = {"iteration": self.iteration, "env_steps": self.env_steps, "wall_time_s": self.wall_time_s,
                           "perf/env_steps_per_s": steps_per_iteration / (t2 - t0),
                           "perf/rollout_steps_per_s": steps_per_iteration / (t1 - t0), "perf/rollout_s": t1 - t0,
                           "perf/update_s": t2 - t1, "train/mean_step_reward": mean_reward,
                           "loss/surrogate": update.surrogate, "loss/value": update.value, "loss/entropy": update.entropy,
                           "policy/kl": update.kl, "policy/learning_rate": update.learning_rate,
                           "policy/action_std": update.action_std, **stats}
                    self._log(row, metrics_file)
                    elapsed = time.time() - session_start
                    done_its = self.iteration - start_iteration
                    if done_its == 1:
                        first_iteration_s = elapsed
                    iteration_s = seconds_per_iteration(elapsed, first_iteration_s, done_its)
                    eta = iteration_s * (cfg.runner.iterations - self.iteration)
                    if budget_s > 0:
                        eta = min(eta, budget_s - elapsed)
                    if self.iteration % cfg.runner.log_interval == 0 or self.iteration == cfg.runner.iterations:
                        print(self._progress_line(row, eta), flush=True)
                    if self.iteration % cfg.runner.save_interval == 0:
                        path = self.save()
                    # after the first iteration nothing is known of the steady rate: only stop past the budget
                    projected_s = elapsed + (iteration_s if done_its > 1 else 0.0)
                    if budget_s > 0 and projected_s > budget_s:
                        print(f"[{cfg.stage}] wall-clock budget of {cfg.runner.max_minutes} min reached at iteration "
                              f"{self.iteration}", flush=True)
                        break
            except (KeyboardInterrupt, Stopped) as stop:
                why = "stopped (SIGTERM)" if isinstance(stop, Stopped) else "interrupted"
                print(f"[{cfg.stage}] {why} at iteration {self.iteration}; saving", flush=True)
            finally:
                path = self.save()
                metrics_file.close()
                self.writer.close()
        print(f"[{cfg.stage}] checkpoint {path} (iteration {self.iteration}, {self.env_steps} env steps, "
              f"{format_duration(self.wall_time_s)})", flush=True)
        return path

    def _log(self, row: dict, metrics_file) -> None:
        for key, value in row.items():
            if key != "iteration" and isinstance(value, (int, float)) and math.isfinite(value):
                self.writer.add_scalar(key, value, self.iteration)
        metrics_file.write(json.dumps(row) + "\n")
        metrics_file.flush()

    def _progress_line(self, row: dict, eta_s: float) -> str:
        ep = (f"ep return {sum(v for k, v in row.items() if k.startswith('reward/')):.2f} "
              f"len {row.get('episode/length_s', float('nan')):.1f}s fell {row.get('episode/fell', float('nan')):.2f} "
              f"reach10s {row.get('episode/reached_ball_10s', float('nan')):.2f} "
              f"goals {row.get('episode/goals', float('nan')):.2f}") if "episode/count" in row else "no episode ended"
        bad = row.get("health/bad_world_steps", 0)
        return (f"[{self.cfg.stage}] it {self.iteration}/{self.cfg.runner.iterations} "
                f"| {row['perf/env_steps_per_s'] / 1e3:.1f}k steps/s (update {row['perf/update_s']:.2f}s) "
                f"| r/step {row['train/mean_step_reward']:.3f} | {ep} | std {row['policy/action_std']:.2f} "
                f"lr {row['policy/learning_rate']:.1e}" + (f" | {bad} bad world-steps" if bad else "")
                + f" | ETA {format_duration(eta_s)}")
