"""Captured CUDA graph steps train the networks as eager ones do: an update's (`runner.update_graphs`) and
a rollout's (`runner.rollout_graphs`), whose draws are fresh at every replay (GPU only: on a CPU both run
the same steps eagerly, which every other learning test covers)."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import pytest
import torch

from warpkick.common.checkpoint import load_checkpoint
from warpkick.common.inherit import inherit
from warpkick.learn import algorithms
from warpkick.learn.algorithms import EnvStep
from warpkick.learn.runner import Runner
from warpkick.sim.env import StrikerEnv
from warpkick.stages import default_config, stage

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need a GPU")

CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"
ENVS, STEPS = 64, 8


@pytest.fixture(autouse=True)
def warp_cpu():
    """The conftest's fixture of this name, which scopes Warp to the CPU, overridden: Warp on the GPU here."""
    yield


def config(name: str, **runner):
    kind = name.split("-")[0]
    if kind == "distill":
        cfg = inherit(default_config("distill", "cuda"), str(CHECKPOINTS / "kick" / "checkpoint.pt"),
                      load_checkpoint(CHECKPOINTS / "kick" / "checkpoint.pt"))
        cfg.dagger.buffer_size, cfg.dagger.mini_batch_size, cfg.dagger.num_mini_batches = 4 * ENVS * STEPS, 128, 6
        cfg.student.encoder = "gru" if name == "distill-gru" else "conv"
        cfg.student.world_batches = name == "distill-worlds"
    else:
        cfg = default_config(kind, "cuda")
    cfg.runner.steps_per_env, cfg.sim.nworld = STEPS, ENVS
    if kind == "adapt":
        cfg.np3o.cost_limit = 0.05
        cfg.warm_start.critic_warmup_iterations = 1  # a critic-only update, then full ones: two captured steps
        cfg.student.frame_store = name == "adapt-frames"
        cfg.student.world_batches = name == "adapt-worlds"
        cfg.algorithm = "ppo_fixed" if name == "adapt-fixed" else ""
    for k, v in runner.items():
        setattr(cfg.runner, k, v)
    return cfg


def train(cfg, updates: int) -> list[torch.Tensor]:
    device = torch.device("cuda")
    torch.manual_seed(0)
    algorithm = algorithms.build(cfg, stage(cfg.stage), StrikerEnv.observation_shapes, StrikerEnv.num_actions,
                                 ENVS, device)
    shapes = StrikerEnv.observation_shapes
    data = torch.Generator(device=device).manual_seed(1)
    for _ in range(updates):
        for _ in range(STEPS):
            obs = {g: torch.randn(ENVS, *shapes[g], device=device, generator=data) for g in ("teacher", "history")}
            algorithm.act(obs)
            reward = torch.randn(ENVS, device=device, generator=data)
            done = torch.rand(ENVS, device=device, generator=data) < 0.1
            algorithm.process_env_step(EnvStep(obs, reward, done, done & (reward > 0), reward, -reward.abs()))
        algorithm.compute_returns(obs)
        assert algorithm.update().finite
    modules = [m for m in vars(algorithm).values() if isinstance(m, torch.nn.Module)]
    return [p.detach().clone() for m in modules for p in m.parameters()]


@pytest.mark.parametrize("name", ["chase", "adapt", "distill", "distill-gru",  # cuDNN's GRU captured too
                                  "adapt-worlds", "distill-worlds"])
def test_captured_update_steps_train_as_eager_ones(name):
    eager = train(config(name, update_graphs=False), 3)
    graphed = train(config(name, update_graphs=True), 3)
    start = train(config(name, update_graphs=False), 0)
    assert any(not torch.equal(a, b) for a, b in zip(eager, start))  # the updates moved the weights
    for a, b in zip(eager, graphed):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-5)


class Feed:
    """A rollout's inputs as the env gives them: the same tensors every step, overwritten in place with
    random data of a generator of their own."""

    def __init__(self, device: torch.device):
        shapes = StrikerEnv.observation_shapes
        self.observations = {g: torch.zeros(ENVS, *shapes[g], device=device) for g in ("teacher", "history")}
        self.reward, self.regularization = torch.zeros(ENVS, device=device), torch.zeros(ENVS, device=device)
        self.done = torch.zeros(ENVS, dtype=torch.bool, device=device)
        self.time_out = torch.zeros_like(self.done)
        self.step = EnvStep(self.observations, self.reward, self.done, self.time_out, self.reward, self.regularization)
        self.data = torch.Generator(device=device).manual_seed(1)

    def observe(self) -> None:
        for obs in self.observations.values():
            obs.copy_(torch.randn(obs.shape, device=obs.device, generator=self.data))

    def answer(self) -> None:
        self.reward.copy_(torch.randn(ENVS, device=self.reward.device, generator=self.data))
        self.done.copy_(torch.randn(ENVS, device=self.done.device, generator=self.data) > 1.28)  # 10 %
        self.time_out.copy_(self.done & (self.reward > 0))
        self.regularization.copy_(-self.reward.abs())


def rollouts(cfg, iterations: int):
    """A learner of `cfg` trained `iterations` rollouts and updates on a `Feed`; the learner, each update's
    logged values and each rollout as stored."""
    device = torch.device("cuda")
    torch.manual_seed(0)
    algorithm = algorithms.build(cfg, stage(cfg.stage), StrikerEnv.observation_shapes, StrikerEnv.num_actions,
                                 ENVS, device)
    feed, logged, stored = Feed(device), [], []
    for _ in range(iterations):
        for _ in range(STEPS):
            feed.observe()
            algorithm.act(feed.observations)
            feed.answer()
            algorithm.process_env_step(feed.step)
        algorithm.compute_returns(feed.observations)
        stats = algorithm.update()
        assert stats.finite
        logged.append(stats.logged())
        stored.append({name: value.clone() for name, value in algorithm.storage.data.items()})
    return algorithm, logged, stored


def numbers(algorithm) -> dict[str, torch.Tensor]:
    """Every tensor of a learner: its state (networks, normalizers, optimizer), its last rollout as stored
    (with the frame stores) and DAgger's buffer."""
    out: dict[str, torch.Tensor] = {}

    def add(prefix: str, value) -> None:
        if isinstance(value, torch.Tensor):
            out[prefix] = value
        elif isinstance(value, dict):
            for k, v in value.items():
                add(f"{prefix}/{k}", v)
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                add(f"{prefix}/{i}", v)

    storage = algorithm.storage
    add("state", algorithm.state_dict())
    add("storage", storage.data)
    add("frame_stores", {name: store.frames for name, store in storage.frame_stores.items()})
    buffer = getattr(algorithm, "buffer", None)
    if buffer is not None:
        add("buffer", {"frames": buffer.frames, "first": buffer.first, **buffer.data})
    return out


@pytest.mark.parametrize("name", ["chase", "adapt", "adapt-frames", "adapt-fixed", "distill", "distill-gru"])
def test_captured_rollout_steps_act_and_store_as_eager_ones(name):
    """Five iterations from one seed: two eager, the captures, two of replays. The steps read their draws
    (`GraphedSteps.draws`, made eagerly), so both learners act on the same numbers. beta anneals over them
    (DAgger), so the replays read a beta and a buffer slot that change on the device."""
    cfgs = [config(name, rollout_graphs=graphed) for graphed in (False, True)]
    for cfg in cfgs:
        cfg.dagger.beta_anneal_iterations = 4  # beta 1, 0.75, 0.5, 0.25, 0
        cfg.ppo.schedule = "fixed"  # no branch of the KL rule to turn a rounding difference into a rate's
    (eager, eager_logged, _), (graphed, graphed_logged, _) = (rollouts(cfg, 5) for cfg in cfgs)
    assert eager.rollout_graphs.captured == 0 and graphed.rollout_graphs.captured == 2 * STEPS
    assert graphed.graphs.captured > 0  # beside the update's graphs
    expected, got = numbers(eager), numbers(graphed)
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        torch.testing.assert_close(got[key], value, rtol=1e-4, atol=1e-5, msg=lambda m, key=key: f"{key}: {m}")
    for a, b in zip(eager_logged, graphed_logged):
        assert b == pytest.approx(a, rel=1e-4, abs=1e-5)


def correlation(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(torch.corrcoef(torch.stack([a.flatten(), b.flatten()]))[0, 1])


@pytest.mark.parametrize("name", ["chase", "adapt", "distill"])
def test_captured_rollout_steps_draw_afresh_at_every_replay(name):
    """With torch's own generator: each replayed step's sampling noise, (action - mean) / std, is standard
    normal (11,776 draws an iteration: 0.1 is over 10 sigma) and uncorrelated with the same step's of the
    iteration before and with the step before's; DAgger's teacher-acted worlds at beta 0.5 are a new half."""
    cfg = config(name, rollout_graphs=True)
    cfg.dagger.beta_start = cfg.dagger.beta_end = 0.5
    algorithm, _, stored = rollouts(cfg, 6)
    assert algorithm.rollout_graphs.captured == 2 * STEPS
    replayed = stored[2:]  # the third iteration captures and replays, the later ones replay
    if name == "distill":
        for before, now in itertools.pairwise(replayed):
            acted, acted_before = now["teacher_acted"], before["teacher_acted"]
            assert 0.35 < float(acted.mean()) < 0.65
            assert 0.35 < float((acted == acted_before).float().mean()) < 0.65
            assert 0.35 < float((acted[1:] == acted[:-1]).float().mean()) < 0.65
        return
    noise = [(s["actions"] - s["mean"]) / s["std"] for s in replayed]
    for z in noise:
        assert abs(float(z.mean())) < 0.1 and abs(float(z.std()) - 1.0) < 0.1
        assert abs(correlation(z[1:], z[:-1])) < 0.1
    for before, now in itertools.pairwise(noise):
        assert abs(correlation(now, before)) < 0.1


def test_a_run_replays_its_rollout_steps_between_the_envs_own(tmp_path):
    """The env's observations and answers are the same tensors every step: a chase run captures its rollout
    steps after their eager ones, replays them, and trains."""
    cfg = default_config("chase", "cuda", smoke=True)
    cfg.sim.nworld, cfg.runner.steps_per_env, cfg.runner.iterations = ENVS, STEPS, 4
    cfg.runner.log_dir, cfg.runner.run_name, cfg.runner.rollout_graphs = str(tmp_path), "graphed", True
    stream = torch.cuda.current_stream()
    try:
        runner = Runner(cfg)
        runner.learn()
    finally:
        torch.cuda.set_stream(stream)  # the env put torch on Warp's stream
    assert runner.algorithm.rollout_graphs.captured == 2 * STEPS
    rows = [json.loads(line) for line in (tmp_path / "graphed" / "metrics.jsonl").read_text().splitlines()]
    assert [row["iteration"] for row in rows] == [1, 2, 3, 4]
    assert all(math.isfinite(row["loss/value"]) and math.isfinite(row["train/mean_step_reward"]) for row in rows)
