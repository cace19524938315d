"""The on-policy runner: rollouts on the device, updates, logs, checkpoints, resume, time budget.

The stage (`warpkick.stages`) names the algorithm (`warpkick.learn.algorithms`: PPO for the teachers,
DAgger for the student, N-P3O to adapt it) and what its networks read; the runner drives it through the
algorithm interface (`algorithms/interface.py`) and knows nothing else of it: it logs the rollout reward,
the update's fields and its summary, notes a learning rate at its rule's floor and ends with the
algorithm's closing note. A taught stage's teacher (`learn.teacher`) is checked with the other inputs. One iteration =
`steps_per_env` env steps of every world (no host copies inside), one update, then one small read of
the episode statistics. Logs go to `metrics.jsonl` in the run folder and to the loggers
(`learn.loggers`: TensorBoard, optionally W&B); with `video_interval` a clip of world 0 every that many
iterations goes to `videos/` and the loggers. `checkpoint.pt` there is rewritten atomically every
`save_interval` iterations, at the end, on Ctrl-C, SIGTERM and when the wall-clock budget runs out, so
`--resume runs/<run>` always works; `model_<iteration>.pt` beside it keeps each save (the newest
`keep`), for `--resume runs/<run>@<iteration>`. A policy with inf/NaN in it is never saved: the run
stops and keeps its last good checkpoint. Whatever can be refused (config, checkpoints, run folder,
device, logger, renderer) is refused before the env is built and before anything is written (`plan`,
which also prints the config's changed fields; `--dry-run` stops there). The run folder also gets
`config.json` (every field) and `git.diff` (the code's commit, status and uncommitted changes).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import torch

from warpkick import stages
from warpkick.common import distributed, run_folder
from warpkick.common.checkpoint import (
    LATEST,
    CheckpointError,
    all_finite,
    check_compatible,
    checkpoint_path,
    current_commit,
    git_state,
    hardware_name,
    history,
    history_name,
    layout_sizes,
    link_checkpoint,
    load_checkpoint,
    remove_orphans,
    save_checkpoint,
)
from warpkick.config import CPU_MINUTES, CPU_WORLDS, StageConfig
from warpkick.kernels.rewards import TERM_NAMES
from warpkick.learn import algorithms, loggers, teacher
from warpkick.learn.algorithms import EnvStep
from warpkick.learn.precision import update_precision
from warpkick.learn.resume import config_changes, continue_metrics, describe, lineage, resumed_run_name
from warpkick.render import backend, clip, video
from warpkick.render.record import Recorder
from warpkick.sim.core import checked_device
from warpkick.sim.env import StrikerEnv


def say(*args, **kwargs) -> None:
    """print, on rank 0 alone under torchrun."""
    if distributed.is_main():
        print(*args, **kwargs)


class NonFiniteError(RuntimeError):
    """The loss, a gradient or the policy became inf / NaN: the run stops without saving that policy."""


class Stopped(Exception):
    """SIGTERM (a scheduler's preemption, `timeout`) arrived: stop the loop and save, as for Ctrl-C."""


@contextlib.contextmanager
def stop_on_sigterm(requests: list[str] | None = None):
    """SIGTERM raises `Stopped` in the loop, as Ctrl-C raises KeyboardInterrupt; with `requests` (several
    ranks, which must stop on the same iteration) SIGTERM and Ctrl-C only append their name to it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        if requests is None:
            raise Stopped
        requests.append(signal.Signals(signum).name)

    signals = (signal.SIGTERM,) if requests is None else (signal.SIGTERM, signal.SIGINT)
    previous = {sig: signal.signal(sig, stop) for sig in signals}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def format_duration(seconds: float) -> str:
    seconds = int(max(seconds, 0))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


def episodes_note(last: dict) -> str:
    return (f"episodes of {last['episode/length_s']:.1f} s, {100 * last['episode/fell']:.0f} % falls"
            if "episode/count" in last else "no episode ended")


def smoke_run_note(stage: str, iterations: int, nworld: int, steps_per_env: int, last: dict) -> list[str]:
    """What a smoke run showed, and what to run next: it is a check that everything runs, not training."""
    gpu_worlds = stages.default_config(stage, "cuda").sim.nworld
    plural = "s" * (iterations != 1)
    return [(f"[{stage}] this was a smoke run ({iterations} iteration{plural} x {nworld} worlds x {steps_per_env} "
             f"steps = {iterations * nworld * steps_per_env:,} env steps): it shows that simulation, learning, logs and "
             f"checkpoints work end to end, not a trained policy (last iteration: {episodes_note(last)}; a teacher "
             "needs tens of millions of steps)"),
            (f"[{stage}] next: train without --smoke (on a CPU a {CPU_MINUTES:g}-minute run of {CPU_WORLDS} worlds on C "
             f"MuJoCo that --resume continues; on a CUDA machine {gpu_worlds} worlds)")]


def cpu_run_note(stage: str, env_steps: int, wall_s: float, run_dir: Path, last: dict,
                 totals: tuple[int, float] | None = None) -> list[str]:
    """What a CPU training run did, and how to continue it (a teacher needs tens of millions of env steps).
    `env_steps` and `wall_s` are this session's; `totals` the run's with the runs it continues, if any."""
    rate = env_steps / max(wall_s, 1e-9)
    in_all = (f"; with the run it continues {totals[0]:,} env steps in {format_duration(totals[1])}"
              if totals else "")
    return [(f"[{stage}] trained {env_steps:,} env steps on the CPU in {format_duration(wall_s)} ({rate:,.0f} env "
             f"steps/s; last iteration: {episodes_note(last)}){in_all}; a teacher needs tens of millions of steps: "
             "hours here, minutes on a GPU"),
            f"[{stage}] continue: python -m warpkick.learn --resume {run_dir} --max-minutes 60"]


def seconds_per_iteration(elapsed_s: float, first_iteration_s: float, done: int) -> float:
    """A session's time per iteration for the ETA and the budget, leaving out its first iteration once
    there are others: that one compiles kernels and captures graphs (over a minute on a cold GPU host),
    and projecting it stopped a 3-minute budget after one iteration."""
    return elapsed_s if done <= 1 else (elapsed_s - first_iteration_s) / (done - 1)


def print_config(cfg: StageConfig, device: str) -> None:
    """The fields of `cfg` that differ from its stage's defaults on `device` (config.json has all of them)."""
    defaults = stages.default_config(cfg.stage, device, cfg.runner.smoke)
    changes = {k: v for k, v in config_changes(defaults.to_dict(), cfg.to_dict()).items() if k != "runner.dry_run"}
    lines = [f"  {k}: {old!r} -> {new!r}" for k, (old, new) in changes.items()] or ["  (none)"]
    kind = "smoke" if cfg.runner.smoke else "cuda" if device.startswith("cuda") else "cpu"
    print(f"[{cfg.stage}] config, changed from the {cfg.stage} defaults for {kind}:", *lines, sep="\n", flush=True)


@dataclasses.dataclass
class Plan:
    """A run that passed every check: what it loads and where it writes (nothing built, nothing written)."""

    cfg: StageConfig
    stage: stages.Stage
    networks: dict
    """What checkpoints record and loads check: every network."""
    run_dir: Path
    parent: dict | None
    warm: dict | None
    lineage: dict | None


def plan(cfg: StageConfig, run_dir: str | Path | None = None) -> Plan:
    """Every refusal (config, checkpoints, run folder, device, logger, renderer), before an env is built
    (seconds on a CPU) and before anything is written; prints the config. `runner.resume` and
    `runner.init` may name a run folder or `<run folder>@<iteration>`; they are set to the file they name."""
    stages.validate(cfg)
    r = cfg.runner
    if r.resume and r.init:
        raise ValueError("give either --runner.resume (continue a run) or --runner.init (warm start), not both")
    stage = stages.stage(cfg.stage)
    algorithms.check(cfg, stage)
    networks = algorithms.networks_for(cfg, stage, StrikerEnv.observation_shapes, StrikerEnv.num_actions)

    def load(path: str, from_stages: tuple[str, ...], purpose: str, fresh: tuple[str, ...] | None = None) -> dict:
        ckpt = load_checkpoint(path)
        check_compatible(ckpt, path, stages=from_stages, purpose=purpose, shapes=layout_sizes(networks),
                         networks=networks, fresh=fresh)
        if not all_finite([ckpt["policy"], ckpt["normalizer"]]):
            raise CheckpointError(f"{path} holds inf/NaN weights (a run that diverged); {purpose} needs an earlier "
                                  "checkpoint")
        return ckpt

    r.resume, r.init = (str(checkpoint_path(spec)) if spec else "" for spec in (r.resume, r.init))
    parent = load(r.resume, (cfg.stage,), f"resuming {cfg.stage!r}") if r.resume else None
    warm = load(r.init, stage.warm_starts, f"warm-starting {cfg.stage!r}",
                fresh=algorithms.algorithm_class(stage, cfg).fresh_on_warm_start) if r.init else None
    if warm:
        algorithms.check_warm_start(cfg, stage, warm)
    if stage.teachers:  # refused here if it does not fit; its algorithm loads it
        teacher.load(cfg, stage, resumed=parent)
    if parent and parent["iteration"] >= r.iterations:
        raise ValueError(f"{r.resume} is at iteration {parent['iteration']}; raise --runner.iterations above it "
                         "to continue")
    if run_dir:
        run_dir = Path(run_dir)
    else:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        run_dir = Path(r.log_dir) / (r.run_name or (resumed_run_name(r.resume, stamp) if r.resume
                                                    else f"{cfg.stage}-{stamp}"))
    if parent and run_dir.resolve() == Path(r.resume).resolve().parent:
        raise run_folder.RunFolderError(f"a resumed run writes a new folder, not {run_dir}, which holds the "
                                        "checkpoint it resumes; leave out --runner.run-name or give another")
    if distributed.is_main():  # the one rank that writes
        run_folder.check(run_dir, r.overwrite)
    device = checked_device(cfg.sim.device)
    loggers.check(cfg)
    if r.video_interval:
        backend.offscreen()
    if distributed.is_main():
        print_config(cfg, device)
    return Plan(cfg, stage, networks, run_dir, parent, warm, lineage(r.resume, parent, cfg) if parent else None)


def pick_torch_threads(requested: int, load: float, cores: int) -> int:
    """The update's torch threads: `requested` where given (> 0), else all `cores` unless the load of
    other jobs as the run starts (`load_of_others`) already fills half of them, then one."""
    if requested < 0:
        raise ValueError(f"runner.torch_threads must be >= 0 (0: from the load), got {requested}")
    if requested:
        return requested
    return 1 if load >= 0.5 * cores else cores


BUSY_FIELDS = (0, 1, 2, 5, 6, 7)
"""/proc/stat's cpu fields of busy time: user, nice, system, irq, softirq, steal (not idle, iowait)."""


def busy_jiffies(proc_stat: str) -> int:
    fields = proc_stat.splitlines()[0].split()
    if fields[0] != "cpu":
        raise ValueError("the first line of /proc/stat is not the cpu total")
    return sum(int(fields[1 + i]) for i in BUSY_FIELDS)


def load_of_others(seconds: float = 1.0, read: Callable[[], str] | None = None,
                   sleep: Callable[[float], None] = time.sleep) -> float:
    """Cores that other work keeps busy now: the machine's busy time over `seconds` while this process
    waits (Linux's /proc/stat); elsewhere the 1-minute load average, which also counts what this process
    itself did just before (a pipeline's evaluation before a leg)."""
    read = read or (lambda: Path("/proc/stat").read_text())
    try:
        before = busy_jiffies(read())
        sleep(seconds)
        return (busy_jiffies(read()) - before) / os.sysconf("SC_CLK_TCK") / seconds
    except (OSError, ValueError):
        return os.getloadavg()[0]


class Runner:
    def __init__(self, cfg: StageConfig, run_dir: str | Path | None = None, clock: Callable[[], float] = time.time):
        checked = plan(cfg, run_dir)
        self.cfg, self.clock = cfg, clock
        self.stop_reason = ""
        """Why `learn` stopped: 'iterations' (all done), 'budget' (max_minutes) or 'signal' (Ctrl-C, SIGTERM)."""
        self.stage, self.networks = checked.stage, checked.networks
        self.run_dir, self.lineage, parent = checked.run_dir, checked.lineage, checked.parent
        r = cfg.runner
        if self.lineage:
            say(f"[{cfg.stage}] resuming {r.resume} at iteration {parent['iteration']} into {self.run_dir}; config "
                  f"changed from the checkpoint's: {describe(self.lineage['config_changes'])}", flush=True)
        say(f"[{cfg.stage}] building {cfg.sim.nworld} worlds (a first run compiles Warp kernels: about a minute)",
              flush=True)
        # each rank its own seed stream (exploration noise, worlds); rank 0's is the run's
        seed = r.seed + distributed.rank() * distributed.SEED_STRIDE
        torch.manual_seed(seed)
        self.torch_threads = torch.get_num_threads()
        if checked_device(cfg.sim.device) == "cpu":
            cores, load = len(os.sched_getaffinity(0)), load_of_others()
            self.torch_threads = pick_torch_threads(r.torch_threads, load, cores)
            torch.set_num_threads(self.torch_threads)
            why = "given" if r.torch_threads else f"load {load:.1f} on {cores} cores as it starts"
            say(f"[{cfg.stage}] torch threads: {self.torch_threads} ({why})", flush=True)
        self.env = StrikerEnv(dataclasses.replace(cfg, runner=dataclasses.replace(r, seed=seed)))
        self.device = self.env.torch_device
        self.algorithm = algorithms.build(cfg, self.stage, StrikerEnv.observation_shapes, self.env.num_actions,
                                          self.env.nworld, self.device)
        self.iteration = 0
        self.env_steps = 0
        self.wall_time_s = 0.0
        self.saved_iteration: int | None = None
        self.lr_floor_updates = 0
        if parent:
            self.algorithm.load_state_dict(parent)
            self.iteration, self.env_steps = parent["iteration"], parent["env_steps"]
            self.wall_time_s = parent["wall_time_s"]
        elif checked.warm:
            self.algorithm.load_state_dict(checked.warm, warm_start=True)
        distributed.broadcast_state(self.algorithm.state_dict())  # every rank starts from rank 0's learner
        self.logger: loggers.Logger | None = None
        self.recorder: Recorder | None = None
        self.clip_iteration = 0

    # --- checkpoints -----------------------------------------------------------------------------

    def checkpoint_payload(self) -> dict:
        return {
            "stage": self.cfg.stage,
            "config": self.cfg.to_dict(),
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "wall_time_s": self.wall_time_s,
            "commit": current_commit(),
            "device": hardware_name(self.device),
            "ranks": distributed.world_size(),
            "networks": self.networks,
            # the weights per second it trained with: the config names only overrides of the table
            "reward_weights": dict(zip(TERM_NAMES, (self.env.scorer.step_weight_np / self.cfg.sim.control_dt).tolist())),
            "parent": self.lineage,
            **self.algorithm.state_dict(),
        }

    def save(self) -> Path:
        """Write checkpoint.pt and model_<iteration>.pt (the same file, hard-linked where the file system
        allows), keeping the newest `runner.keep` of the history; nothing if the policy, normalizer or
        optimizer state holds an inf or NaN."""
        payload = self.checkpoint_payload()
        if not all_finite(payload):
            raise NonFiniteError(self._not_saved(f"iteration {self.iteration}: the policy holds inf/NaN values"))
        path = self.run_dir / LATEST
        save_checkpoint(path, payload)
        link_checkpoint(path, self.run_dir / history_name(self.iteration))
        if self.cfg.runner.keep:
            for old in list(history(self.run_dir).values())[:-self.cfg.runner.keep]:
                old.unlink()
        self.saved_iteration = self.iteration
        return path

    def _not_saved(self, what: str) -> str:
        if self.saved_iteration is not None:
            kept = f"the last good checkpoint, {self.run_dir / 'checkpoint.pt'} (iteration {self.saved_iteration}), is kept"
        elif self.lineage:
            kept = f"this run saved no checkpoint; the one it resumed, {self.cfg.runner.resume}, is untouched"
        else:
            kept = "this run saved no checkpoint"
        return (f"{what}; stopped without saving it: {kept}. An inf/NaN reward, observation or a diverging update "
                "causes this: check the reward weights and the config")

    # --- training --------------------------------------------------------------------------------

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def rollout(self) -> None:
        """`steps_per_env` steps of every world from the env's current observations, then the returns;
        while a clip is being recorded, world 0 of each step is captured too."""
        env, algorithm = self.env, self.algorithm
        with torch.no_grad():
            for _ in range(self.cfg.runner.steps_per_env):
                _, reward, done, time_out = env.step(algorithm.act(env.observations))
                algorithm.process_env_step(EnvStep(env.observations, reward, done, time_out, env.task_reward,
                                                   env.regularization_reward, env.reward_terms))
                if self.recorder and self.recorder.steps < self.clip_steps:
                    self.recorder.capture()
            algorithm.compute_returns(env.observations)

    # --- training clips ----------------------------------------------------------------------------

    @property
    def clip_steps(self) -> int:
        return max(1, self.env.steps(self.cfg.runner.video_length_s))

    def _start_clip(self) -> None:
        """Every `video_interval` iterations: record world 0 from now (over as many rollouts as it takes)."""
        interval = self.cfg.runner.video_interval
        if interval and distributed.is_main() and self.recorder is None and self.iteration % interval == 0:
            self.recorder, self.clip_iteration = Recorder(self.env, worlds=1), self.iteration
            self.recorder.capture()

    def _finish_clip(self, force: bool = False) -> None:
        """Write the clip (videos/iteration_<N>.mp4, N its first iteration) once it is long enough, or,
        `force`d at the end of the run, what there is of it; and log it."""
        if self.recorder is None or (self.recorder.steps < self.clip_steps and not force):
            return
        rec, self.recorder = self.recorder.recording(), None
        path = self.run_dir / "videos" / f"iteration_{self.clip_iteration}.mp4"
        images = list(clip.render(self.env.mjm, rec, size=self.cfg.runner.video_size,
                                  title=f"{self.cfg.stage} iteration {self.clip_iteration}"))
        fps = 1.0 / (clip.frame_stride(rec.control_dt, clip.FPS) * rec.control_dt)
        video.write(path, images, fps, overwrite=True)
        self.logger.clip("video/world0", path, images, fps, self.clip_iteration)
        say(f"[{self.cfg.stage}] clip {path} ({len(images)} frames)", flush=True)

    def learn(self) -> Path:
        """Train to `runner.iterations` (or the budget, Ctrl-C, SIGTERM) and save; returns the checkpoint."""
        cfg = self.cfg
        start_iteration, start_env_steps, start_wall_s = self.iteration, self.env_steps, self.wall_time_s
        if not distributed.is_main():  # rank 0 alone writes; the others train beside it
            self._train(None)
            return self.run_dir / "checkpoint.pt"
        with run_folder.claim(self.run_dir, cfg.runner.overwrite):
            (self.run_dir / "config.json").write_text(cfg.to_json())
            (self.run_dir / "git.diff").write_text(git_state())
            with (self.run_dir / "metrics.jsonl").open("w") as metrics_file:
                if self.lineage:
                    remove_orphans(cfg.runner.resume)  # a save of the parent killed mid-write
                    copied = continue_metrics(Path(cfg.runner.resume).parent, self.iteration, metrics_file)
                    (self.run_dir / "parent.json").write_text(json.dumps({**self.lineage, "metrics_rows": copied},
                                                                         indent=1))
                self.logger = loggers.Logger(cfg, self.run_dir)
                try:
                    last = self._train(metrics_file)
                    self._finish_clip(force=True)
                finally:
                    self.logger.close()
            path = self.save()
        session = (self.env_steps - start_env_steps, self.wall_time_s - start_wall_s)
        totals = (self.env_steps, self.wall_time_s) if self.lineage else None
        in_all = f"; {totals[0]:,} env steps, {format_duration(totals[1])} with the runs it continues" if totals else ""
        say(f"[{cfg.stage}] checkpoint {path} (iteration {self.iteration}: {session[0]:,} env steps in "
            f"{format_duration(session[1])}{in_all})", flush=True)
        floor = self.algorithm.learning_rate_floor
        if self.lr_floor_updates:
            say(f"[{cfg.stage}] the learning rate sat at {floor.rule}'s floor ({floor.rate:g}) after "
                f"{self.lr_floor_updates} of this session's updates", flush=True)
        note = self.algorithm.closing_note(cfg, path)
        if note:
            say(note, flush=True)
        elif cfg.runner.smoke:
            for line in smoke_run_note(cfg.stage, self.iteration - start_iteration,
                                       self.env.nworld * distributed.world_size(),
                                       cfg.runner.steps_per_env, last):
                say(line, flush=True)
        elif self.device.type == "cpu":
            for line in cpu_run_note(cfg.stage, *session, self.run_dir, last, totals):
                say(line, flush=True)
        return path

    def _train(self, metrics_file) -> dict:
        """The loop; returns the last logged row. Ctrl-C and SIGTERM end it as the budget does; with
        several ranks the ranks agree after every iteration whether one of them must stop.
        `metrics_file` is None on the ranks that do not write."""
        cfg = self.cfg
        budget_s = cfg.runner.max_minutes * 60.0
        start_iteration, session_start, first_iteration_s = self.iteration, self.clock(), 0.0
        steps_per_iteration = cfg.runner.steps_per_env * self.env.nworld * distributed.world_size()
        ranks = f" x {distributed.world_size()} ranks" if distributed.active() else ""
        say(f"[{cfg.stage}] {self.env.nworld} worlds on {self.env.device}{ranks}, {steps_per_iteration} steps/iteration, "
              f"iterations {self.iteration}->{cfg.runner.iterations}, run dir {self.run_dir}", flush=True)
        self.env.reset()
        row: dict = {}
        self.stop_reason = "iterations"
        requests: list[str] | None = [] if distributed.active() else None
        with stop_on_sigterm(requests):
            try:
                while self.iteration < cfg.runner.iterations:
                    self._start_clip()
                    t0 = self.clock()
                    self.rollout()
                    mean_reward = float(distributed.mean(self.algorithm.rollout_reward()))
                    self._sync()
                    t1 = self.clock()
                    with update_precision(cfg.runner.update_precision, self.device):
                        update = self.algorithm.update()
                    self._sync()
                    t2 = self.clock()
                    if not update.finite:
                        name = self.stage.algorithm_of(self.cfg).upper()
                        what = f"iteration {self.iteration + 1}: the {name} loss or gradient"
                        raise NonFiniteError(self._not_saved(f"{what} is inf/NaN"))
                    self.iteration += 1
                    self.env_steps += steps_per_iteration
                    self.wall_time_s += t2 - t0
                    stats = distributed.merge_episode_statistics(self.env.episode_statistics())
                    row = {"iteration": self.iteration, "env_steps": self.env_steps, "wall_time_s": self.wall_time_s,
                           "perf/env_steps_per_s": steps_per_iteration / (t2 - t0),
                           "perf/rollout_steps_per_s": steps_per_iteration / (t1 - t0), "perf/rollout_s": t1 - t0,
                           "perf/update_s": t2 - t1, "perf/torch_threads": self.torch_threads,
                           "train/mean_step_reward": mean_reward, **update.logged(), **stats}
                    self._note_learning_rate()
                    if metrics_file is not None:
                        self._log(row, metrics_file)
                    elapsed = self.clock() - session_start
                    done_its = self.iteration - start_iteration
                    if done_its == 1:
                        first_iteration_s = elapsed
                    iteration_s = seconds_per_iteration(elapsed, first_iteration_s, done_its)
                    eta = iteration_s * (cfg.runner.iterations - self.iteration)
                    if budget_s > 0:
                        eta = min(eta, budget_s - elapsed)
                    if self.iteration % cfg.runner.log_interval == 0 or self.iteration == cfg.runner.iterations:
                        say(self._progress_line(row, update.summary(), eta), flush=True)
                    if self.iteration % cfg.runner.save_interval == 0 and metrics_file is not None:
                        self.save()
                    self._finish_clip()
                    # after the first iteration nothing is known of the steady rate: only stop past the budget
                    projected_s = elapsed + (iteration_s if done_its > 1 else 0.0)
                    over_budget = budget_s > 0 and projected_s > budget_s
                    if requests is not None and distributed.any_rank(over_budget or bool(requests), self.device):
                        why = ", ".join(requests) or "the wall-clock budget, on a rank"
                        say(f"[{cfg.stage}] every rank stops at iteration {self.iteration} ({why}); saving", flush=True)
                        self.stop_reason = "signal" if requests else "budget"
                        break
                    if over_budget:
                        self.stop_reason = "budget"
                        say(f"[{cfg.stage}] wall-clock budget of {cfg.runner.max_minutes} min reached at iteration "
                              f"{self.iteration}", flush=True)
                        break
            except (KeyboardInterrupt, Stopped) as stop:
                self.stop_reason = "signal"
                why = "stopped (SIGTERM)" if isinstance(stop, Stopped) else "interrupted"
                say(f"[{cfg.stage}] {why} at iteration {self.iteration}; saving", flush=True)
        return row

    def _note_learning_rate(self) -> None:
        """Count the updates that end at the floor of the algorithm's learning-rate rule, and say so the first time."""
        floor = self.algorithm.learning_rate_floor
        if floor is None or self.algorithm.learning_rate > floor.rate * 1.001:
            return
        self.lr_floor_updates += 1
        if self.lr_floor_updates == 1:
            say(f"[{self.cfg.stage}] it {self.iteration}: the learning rate is at {floor.rule}'s floor {floor.rate:g} "
                f"({floor.why})", flush=True)

    def _log(self, row: dict, metrics_file) -> None:
        self.logger.scalars(row, self.iteration)
        metrics_file.write(json.dumps(row) + "\n")
        metrics_file.flush()

    def _progress_line(self, row: dict, summary: str, eta_s: float) -> str:
        ep = (f"ep return {sum(v for k, v in row.items() if k.startswith('reward/')):.2f} "
              f"len {row.get('episode/length_s', float('nan')):.1f}s fell {row.get('episode/fell', float('nan')):.2f} "
              f"reach10s {row.get('episode/reached_ball_10s', float('nan')):.2f} "
              f"goals {row.get('episode/goals', float('nan')):.2f}") if "episode/count" in row else "no episode ended"
        bad = row.get("health/bad_world_steps", 0)
        return (f"[{self.cfg.stage}] it {self.iteration}/{self.cfg.runner.iterations} "
                f"| {row['perf/env_steps_per_s'] / 1e3:.1f}k steps/s (update {row['perf/update_s']:.2f}s) "
                f"| r/step {row['train/mean_step_reward']:.3f} | {ep} | {summary}"
                + (f" | {bad} bad world-steps" if bad else "")
                + f" | ETA {format_duration(eta_s)}")
