"""Histories kept as frames (a rollout's `FrameStore`, DAgger's `HistoryBuffer`) give back the env's own
histories; a student reads them as it reads whole histories; a bf16 update moves the weights as fp32's."""

from __future__ import annotations

import pytest
import torch

from warpkick.common.modules import Student, WorldHistories
from warpkick.config import StudentConfig
from warpkick.kernels import observations
from warpkick.learn.precision import update_precision
from warpkick.learn.storage import HistoryBuffer, IndexedHistories, RolloutStorage, episode_first_columns
from warpkick.sim.env import StrikerEnv
from warpkick.stages import default_config

H, F = observations.HISTORY_LENGTH, observations.STUDENT_DIM


@pytest.fixture(scope="module")
def rollout():
    """150 steps of 3 worlds whose episodes last at most 1.3 s (65 steps, more than a history's 50): histories
    cleared by a reset, partly filled and full."""
    cfg = default_config("chase", "cpu", smoke=True)
    cfg.sim.nworld, cfg.sim.device = 3, "cpu"
    cfg.randomization.enabled = False
    cfg.task.episode_length_s = 1.3
    env = StrikerEnv(cfg, history=True)
    env.reset()
    torch.manual_seed(0)
    histories, dones = [], []
    for _ in range(150):
        histories.append(env.observations["history"].clone())
        _, _, done, _ = env.step(0.3 * torch.randn(env.nworld, env.num_actions))
        dones.append(done.clone())
    return torch.stack(histories), torch.stack(dones)


def test_a_rollouts_frame_store_gives_back_every_history_the_env_gave(rollout):
    histories, dones = rollout
    steps = 30
    oldest_frames = []
    for start in range(0, 150, steps):  # five rollouts, each from where the env was
        storage = RolloutStorage(steps, 3, {"history": (H, F), "dones": ()}, torch.device("cpu"), histories=("history",))
        for t in range(steps):
            storage.add(history=histories[start + t], dones=dones[start + t].float())
        expected = histories[start:start + steps].flatten(0, 1)
        oldest_frames.append(expected[:, 0])
        torch.manual_seed(start)
        (batch,) = storage.minibatches(("history", "dones"), 1, 1)
        torch.manual_seed(start)
        order = torch.randperm(steps * 3)
        assert isinstance(batch["history"], IndexedHistories)
        torch.testing.assert_close(batch["history"].materialize(), expected[order], rtol=0, atol=0)
        torch.testing.assert_close(batch["dones"], dones[start:start + steps].flatten(0, 1).float()[order])
    oldest = torch.cat(oldest_frames)
    assert (oldest == 0).all(-1).any() and (oldest != 0).any(-1).any()  # cleared histories and full ones
    assert dones.sum() >= 6


def test_dagger_buffer_of_frames_gives_back_the_newest_histories_across_iterations(rollout):
    histories, dones = rollout
    buffer = HistoryBuffer(3 * 40, 3, H, F, {"labels": (2,)}, torch.device("cpu"))
    started = torch.zeros(3, dtype=torch.bool)
    for t in range(150):
        buffer.add(histories[t], started, labels=torch.full((3, 2), float(t)))
        started = dones[t]
        held = buffer.held(("labels",))
        kept = min(t + 1, 40)
        torch.testing.assert_close(held["history"], histories[t + 1 - kept:t + 1].flatten(0, 1), rtol=0, atol=0)
        assert held["labels"][:, 0].tolist() == [float(s) for s in range(t + 1 - kept, t + 1) for _ in range(3)]


def test_dagger_buffer_windows_hold_every_steps_history_the_env_gave(rollout):
    histories, dones = rollout
    buffer = HistoryBuffer(3 * 40, 3, H, F, {"labels": (2,)}, torch.device("cpu"), window=10)
    started = torch.zeros(3, dtype=torch.bool)
    for t in range(150):
        buffer.add(histories[t], started, labels=torch.full((3, 2), float(t)))
        started = dones[t]
        if (t + 1) % 10 or t < 39:
            continue
        (inputs,) = buffer.index_batches(4 * 3 * 10, 1)  # every held window of every world
        batch = buffer.gather(("labels",), inputs)
        times = batch["labels"][:, 0].long()  # the samples' own steps, step-major within each window
        worlds = inputs["frame_rows"][:, 0] % 3
        assert isinstance(batch["history"], WorldHistories)
        expected = histories[times, worlds.repeat(10)]
        torch.testing.assert_close(batch["history"].materialize(), expected, rtol=0, atol=0)
        assert sorted(times.tolist()) == sorted([s for s in range(t - 39, t + 1) for _ in range(3)])
    assert inputs["cuts"].shape[0] >= 2  # windows in which an episode begins
    with pytest.raises(ValueError, match="multiple of 30"):
        HistoryBuffer(3 * 35, 3, H, F, {}, torch.device("cpu"), window=10)


class SlicedBuffer:
    """The aggregation buffer's writes as they were, at host slices of a Python step count: the reference
    of `HistoryBuffer.write`'s, at the slot of a device count (which a captured rollout step replays)."""

    def __init__(self, buffer: HistoryBuffer):
        self.n, self.h, self.steps = buffer.num_envs, buffer.history_length, buffer.steps
        self.frames, self.first = torch.zeros_like(buffer.frames), torch.zeros_like(buffer.first)
        self.labels = torch.zeros_like(buffer.data["labels"])
        self.time, self._first = 0, torch.zeros(self.n, dtype=torch.long)

    def add(self, history: torch.Tensor, started: torch.Tensor, labels: torch.Tensor) -> None:
        n = self.n
        if self.time == 0:
            for k in range(self.h - 1):
                slot = (k - (self.h - 1)) % self.steps
                self.frames[slot * n:(slot + 1) * n] = history[:, k]
            self._first.fill_(-(self.h - 1))
        slot = self.time % self.steps
        self.frames[slot * n:(slot + 1) * n] = history[:, -1]
        self._first = torch.where(started, self.time, self._first)
        self.first[slot] = self._first
        self.labels[slot] = labels
        self.time += 1


def test_the_buffers_writes_at_its_device_count_land_where_host_slices_put_them():
    buffer = HistoryBuffer(4 * 7, 4, 5, 3, {"labels": (2,)}, torch.device("cpu"))  # a ring of 7 + 4 steps
    sliced = SlicedBuffer(buffer)
    data = torch.Generator().manual_seed(0)
    for t in range(40):  # the ring turns over three times
        history, labels = torch.randn(4, 5, 3, generator=data), torch.randn(4, 2, generator=data)
        started = torch.rand(4, generator=data) < 0.2
        buffer.add(history, started, labels=labels)
        sliced.add(history, started, labels)
        assert buffer.time == int(buffer._time) == t + 1
        assert torch.equal(buffer.frames, sliced.frames) and torch.equal(buffer.first, sliced.first)
        assert torch.equal(buffer.data["labels"], sliced.labels)


def assert_same_gradients(student: Student, batch, whole: torch.Tensor, atol: float) -> None:
    """The student's gradients of a loss on its actions' mean are the same from `batch` (histories as
    frames) as from the `whole` histories."""
    grads = []
    for histories in (batch, whole):
        student.zero_grad()
        student.distribution(histories).mean.square().sum().backward()
        grads.append([p.grad.clone() for p in student.parameters() if p.grad is not None])
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=atol)


def test_a_student_reads_histories_as_frames_as_it_reads_them_whole():
    torch.manual_seed(0)
    student = Student(F, H, 23, StudentConfig())
    frames = torch.randn(1 + 40, F)
    rows = torch.randint(0, 41, (16, H))
    indexed = IndexedHistories(frames, rows)
    whole = student(indexed.materialize())
    torch.testing.assert_close(student.forward_indexed(indexed), whole, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(student.distribution(indexed).mean, whole, rtol=1e-5, atol=1e-6)
    assert_same_gradients(student, indexed, indexed.materialize(), atol=1e-6)


def world_rollout(steps: int, worlds: int, dones_at: dict[int, list[int]]) -> RolloutStorage:
    """A rollout of random normalized histories, consistent as an env's (each step's history the last one
    shifted by its newest frame, cleared to the zero frame at an episode's start), stored for minibatches
    of whole worlds; `dones_at`: world -> the steps whose done ends its episode."""
    zero = torch.randn(F)
    storage = RolloutStorage(steps, worlds, {"history": (H, F), "dones": ()}, torch.device("cpu"),
                             histories=("history",), world_batches=True)
    storage.frame_stores["history"].set_zero_frame(zero)
    history = torch.randn(worlds, H, F)
    history[0, :10] = zero  # world 0 began its episode 40 steps before the rollout
    for t in range(steps):
        dones = torch.tensor([float(t in dones_at.get(w, [])) for w in range(worlds)])
        storage.add(history=history.clone(), dones=dones)
        history = torch.cat([history[:, 1:], torch.randn(worlds, 1, F)], dim=1)
        history[dones > 0, :-1] = zero
    return storage


def test_minibatches_of_whole_worlds_hold_every_steps_history_as_the_frame_store_gives_it():
    # world 1 begins three episodes in the rollout (two dones 2 steps apart), world 3 one
    storage = world_rollout(8, 5, {1: [1, 3], 3: [5]})
    torch.manual_seed(0)
    batches = list(storage.index_batches(("history", "dones"), 1, 1))
    (inputs,) = batches
    assert inputs["cuts:history"].shape == (3, 5)  # a world's third episode: three per world
    worlds = storage.gather(("history", "dones"), inputs)["history"]
    assert isinstance(worlds, WorldHistories)
    first = episode_first_columns(storage["dones"], H)
    rows = storage.frame_stores["history"].rows(inputs["samples"], first)
    reference = IndexedHistories(storage.frame_stores["history"].frames, rows).materialize()
    torch.testing.assert_close(worlds.materialize(), reference, rtol=0, atol=0)
    assert (rows == 0).any() and (first > 0).sum() == 8  # cleared frames; the post-reset steps of worlds 1 (6), 3 (2)
    two = list(storage.index_batches(("history",), 5, 2))
    assert len(two) == 10 and all(b["worlds"].shape == (1,) for b in two)
    assert sorted(torch.cat([b["worlds"] for b in two[:5]]).tolist()) == list(range(5))  # an epoch: every world
    critic_only = storage.gather(("dones",), next(storage.index_batches(("dones",), 1, 1)))  # a critic warm-up's
    assert critic_only.keys() == {"dones"} and critic_only["dones"].shape == (8 * 5,)
    with pytest.raises(ValueError, match="divides them"):
        next(storage.index_batches(("history",), 3, 1))


@pytest.mark.parametrize("conv_matmul", [True, False])
def test_a_student_reads_whole_worlds_as_it_reads_their_histories_whole(conv_matmul):
    torch.manual_seed(0)
    student = Student(F, H, 23, StudentConfig(conv_matmul=conv_matmul))
    storage = world_rollout(6, 4, {0: [0, 2], 2: [4]})
    inputs = next(storage.index_batches(("history",), 2, 1))  # two of the four worlds
    worlds = storage.gather(("history",), inputs)["history"]
    whole = student(worlds.materialize())
    torch.testing.assert_close(student.forward_worlds(worlds), whole, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(student.distribution(worlds).mean, whole, rtol=1e-5, atol=1e-5)
    assert_same_gradients(student, worlds, worlds.materialize(), atol=1e-5)
    with pytest.raises(ValueError, match="GRU"):
        Student(F, H, 23, StudentConfig(encoder="gru")).forward_worlds(worlds)


def test_a_bf16_update_moves_the_weights_as_the_fp32_one():
    torch.manual_seed(0)
    start = Student(F, H, 23, StudentConfig())
    history, labels = torch.randn(256, H, F), 0.3 * torch.randn(256, 23)
    moved = {}
    for precision in ("fp32", "bf16"):
        student = Student(F, H, 23, StudentConfig())
        student.load_state_dict(start.state_dict())
        optimizer = torch.optim.Adam(student.parameters(), lr=1e-3)
        for _ in range(5):
            with update_precision(precision, torch.device("cpu")):
                loss = (student.distribution(history).mean - labels).square().mean()
            assert loss.dtype == torch.float32
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        moved[precision] = torch.cat([(p - q).flatten() for p, q in zip(student.parameters(), start.parameters())])
    fp32, bf16 = moved["fp32"], moved["bf16"]
    assert not torch.equal(fp32, bf16)  # bf16 did compute the forward pass
    assert torch.nn.functional.cosine_similarity(fp32, bf16, dim=0) > 0.95
    assert (bf16.norm() / fp32.norm() - 1).abs() < 0.05
    with pytest.raises(ValueError, match="update_precision must be one of"):
        with update_precision("fp16", torch.device("cpu")):
            pass
