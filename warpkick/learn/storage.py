"""Rollout storage on the learner's device with named fields, and generalized advantage estimation.

An algorithm declares the fields it keeps, by name and per-env shape: the observation groups its
networks read (`teacher`, `history`, ...), actions and their statistics, rewards, dones, and whatever
else it learns from (a DAgger student: the teacher's actions; N-P3O: costs and cost values). Each
field is a (num_steps, num_envs, *shape) tensor, filled one step at a time.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping

import torch

from warpkick.common.modules import IndexedHistories, WorldHistories


def gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, last_values: torch.Tensor,
        gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Returns and advantages over a (T, N, *channels) rollout (N-P3O's costs: a channel per cost);
    the (T, N) `dones` cut the bootstrap after a step."""
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(last_values)
    next_values = last_values
    dones = dones.reshape(dones.shape + (1,) * (rewards.dim() - dones.dim()))
    for t in reversed(range(rewards.shape[0])):
        not_done = 1.0 - dones[t]
        delta = rewards[t] + gamma * not_done * next_values - values[t]
        running = delta + gamma * lam * not_done * running
        advantages[t] = running
        next_values = values[t]
    return advantages + values, advantages


class RolloutStorage:
    def __init__(self, num_steps: int, num_envs: int, fields: dict[str, tuple[int, ...]], device: torch.device,
                 histories: tuple[str, ...] = (), dtypes: Mapping[str, torch.dtype] | None = None,
                 world_batches: bool = False):
        """`histories`: fields of (H, F) histories kept in a `FrameStore` (they need a `dones` field) and
        given to minibatches as `IndexedHistories`; `dtypes`: fields kept in another dtype than fp32 (what
        is written is cast to it); `world_batches`: minibatches of whole worlds (every step of
        num_envs / num_mini_batches worlds), the histories given as `WorldHistories`."""
        self.num_steps, self.num_envs, self.device = num_steps, num_envs, device
        self.world_batches = world_batches
        if world_batches and not histories:
            raise ValueError("minibatches of whole worlds read their histories from a frame store: give `histories`")
        self.fields = dict(fields)
        if histories and "dones" not in fields:
            raise ValueError("a rollout storage of histories as frames needs the `dones` field")
        self.frame_stores = {name: FrameStore(num_steps, num_envs, *fields[name], device) for name in histories}
        dtypes = dtypes or {}
        self.data = {name: torch.zeros(num_steps, num_envs, *shape, device=device, dtype=dtypes.get(name))
                     for name, shape in fields.items() if name not in self.frame_stores}
        self.step = 0

    def __getitem__(self, name: str) -> torch.Tensor:
        return self.data[name]

    def add(self, **values: torch.Tensor) -> None:
        """One step of every declared field."""
        self.write(**values)
        self.step += 1

    def write(self, **values: torch.Tensor) -> None:
        """`add` without moving on to the next step: the device's part, which a captured rollout step
        (`learn.graphs`) replays into the rows of its step; its caller then moves on (`step += 1`)."""
        if self.step >= self.num_steps:
            raise RuntimeError("rollout storage is full: call clear() after each update")
        if values.keys() != self.fields.keys():
            raise ValueError(f"a step must give every field: {sorted(self.fields)}, got {sorted(values)}")
        for name, value in values.items():
            if name in self.frame_stores:
                self.frame_stores[name].add(self.step, value)
            else:
                self.data[name][self.step].copy_(value)

    def clear(self) -> None:
        self.step = 0

    def put(self, name: str, value: torch.Tensor) -> None:
        """Set a computed field (returns, advantages, ...) in place where it exists: captured update steps
        (`learn.graphs`) read it at its first address."""
        if name in self.data and self.data[name].shape == value.shape:
            self.data[name].copy_(value)
        else:
            self.data[name] = value

    def compute_returns(self, last_values: torch.Tensor, gamma: float, lam: float, normalize: bool,
                        rewards: str = "rewards", values: str = "values", out: str = "") -> None:
        """`<out>returns` and `<out>advantages` from the `rewards` and `values` fields (N-P3O computes its
        cost returns the same way, with out="cost_")."""
        returns, advantages = gae(self.data[rewards], self.data[values], self.data["dones"], last_values, gamma, lam)
        if normalize:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        self.put(f"{out}returns", returns)
        self.put(f"{out}advantages", advantages)

    def index_batches(self, names: tuple[str, ...], num_mini_batches: int,
                      num_epochs: int) -> Iterator[dict[str, torch.Tensor]]:
        """`num_epochs` random permutations of the steps, each cut into `num_mini_batches` batches: each
        batch's flat sample indices (`samples`) and its histories' frame-store rows (`rows:<name>`), which
        `gather` turns into the batch."""
        if self.world_batches:
            yield from self.world_index_batches(num_mini_batches, num_epochs)
            return
        batch = self.num_steps * self.num_envs
        size = batch // num_mini_batches
        stores = {k: (self.frame_stores[k], episode_first_columns(self.data["dones"], self.frame_stores[k].history_length))
                  for k in names if k in self.frame_stores}
        for _ in range(num_epochs):
            perm = torch.randperm(batch, device=self.device)
            for i in range(num_mini_batches):
                idx = perm[i * size:(i + 1) * size]
                yield {"samples": idx, **{f"rows:{k}": store.rows(idx, first) for k, (store, first) in stores.items()}}

    def world_index_batches(self, num_mini_batches: int, num_epochs: int) -> Iterator[dict[str, torch.Tensor]]:
        """`index_batches` of whole worlds: `num_epochs` random permutations of the worlds, each cut into
        `num_mini_batches` batches of every step of its worlds (`worlds`, the samples step-major), and per
        history field each step's episode within the rollout and the episodes' first columns
        (`WorldHistories`). Reads the most episodes a world began in this rollout (one host read per
        update): a batch's shapes, so that a captured step (`learn.graphs`) is captured once per count."""
        if self.num_envs % num_mini_batches:
            raise ValueError(f"minibatches of whole worlds split the {self.num_envs} worlds evenly: give a "
                             f"num_mini_batches that divides them (not {num_mini_batches})")
        size = self.num_envs // num_mini_batches
        cuts = {}
        for k, store in self.frame_stores.items():  # the same episodes for every field, cut at its own columns
            episodes, cuts[k] = episodes_and_cuts(episode_first_columns(self.data["dones"], store.history_length))
        steps = torch.arange(self.num_steps, device=self.device)[:, None] * self.num_envs
        for _ in range(num_epochs):
            perm = torch.randperm(self.num_envs, device=self.device)
            for i in range(num_mini_batches):
                worlds = perm[i * size:(i + 1) * size]
                yield {"samples": (steps + worlds).flatten(), "worlds": worlds, "episodes": episodes[:, worlds],
                       **{f"cuts:{k}": c[:, worlds] for k, c in cuts.items()}}

    def gather(self, names: tuple[str, ...], inputs: dict[str, torch.Tensor]) -> dict:
        idx = inputs["samples"]
        if "worlds" in inputs:
            return {k: WorldHistories(self.frame_stores[k].by_world[inputs["worlds"]], self.frame_stores[k].frames[0],
                                      inputs["episodes"], inputs[f"cuts:{k}"], self.frame_stores[k].history_length)
                    if k in self.frame_stores else self.data[k].flatten(0, 1)[idx] for k in names}
        return {k: IndexedHistories(self.frame_stores[k].frames, inputs[f"rows:{k}"]) if k in self.frame_stores
                else self.data[k].flatten(0, 1)[idx] for k in names}

    def minibatches(self, names: tuple[str, ...], num_mini_batches: int,
                    num_epochs: int) -> Iterator[dict[str, torch.Tensor]]:
        """`index_batches`' batches of `names`."""
        for inputs in self.index_batches(names, num_mini_batches, num_epochs):
            yield self.gather(names, inputs)


def episode_first_columns(dones: torch.Tensor, history_length: int) -> torch.Tensor:
    """(T, N): the frame-store column of the first frame of each step's episode (0: it began before the
    rollout, whose first history the store holds as it came), from the (T, N) dones (a done at step t makes
    step t + 1's observation a new episode's first; a history holds only frames of its own episode)."""
    steps = torch.arange(dones.shape[0], device=dones.device)[:, None]
    started = torch.zeros_like(dones, dtype=torch.bool)
    started[1:] = dones[:-1] > 0
    return torch.where(started, steps + history_length - 1, 0).cummax(0).values


def episodes_and_cuts(first_columns: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """From (..., T, N) columns of the first frame of each step's episode: each step's episode within its
    T steps, (..., T, N) (0 the one the steps begin in), and each episode's first column, (..., K, N), K the
    most episodes any world's T steps hold (one host read; a `WorldHistories` batch's shapes)."""
    changed = torch.zeros_like(first_columns)
    changed[..., 1:, :] = first_columns[..., 1:, :] != first_columns[..., :-1, :]
    episodes = changed.cumsum(-2)
    most = int(episodes[..., -1, :].max()) + 1
    cuts = first_columns.new_zeros((*first_columns.shape[:-2], most, first_columns.shape[-1]))
    return episodes, cuts.scatter_(-2, episodes, first_columns)


def history_rows(first_columns: torch.Tensor, steps: torch.Tensor, worlds: torch.Tensor, history_length: int,
                 columns: int) -> torch.Tensor:
    """(B, H) frame-store rows of the histories of (step, world) samples: row 1 + world * columns + column,
    the frames of step t in columns t .. t + H - 1, those before the episode's first frame row 0 (the zero
    frame, as the env clears a new episode's history)."""
    column = steps[:, None] + torch.arange(history_length, device=steps.device)
    rows = 1 + worlds[:, None] * columns + column
    return torch.where(column >= first_columns[steps, worlds][:, None], rows, 0)


def set_zero_frames(storage: RolloutStorage, normalizer, history: torch.Tensor) -> None:
    """At a rollout's first step, give each of `storage`'s frame stores its zero frame as stored: the
    (frozen) `normalizer`'s image of a cleared frame of `history`."""
    if storage.step == 0:
        for store in storage.frame_stores.values():
            store.set_zero_frame(normalizer(torch.zeros_like(history[:1, -1]))[0])


class FrameStore:
    """A rollout's histories kept as frames: per world the history of the rollout's first step (H frames)
    and each later step's newest frame, in time order (H - 1 + T columns), and row 0 the zero frame. A
    step's history is H consecutive columns of its world (`history_rows`): 1 / H of the memory, and a
    network that embeds each frame embeds each once (`common.modules.IndexedHistories`)."""

    def __init__(self, num_steps: int, num_envs: int, history_length: int, frame_dim: int, device: torch.device):
        self.num_steps, self.num_envs, self.history_length = num_steps, num_envs, history_length
        self.columns = history_length - 1 + num_steps
        self.frames = torch.zeros(1 + num_envs * self.columns, frame_dim, device=device)
        self.by_world = self.frames[1:].view(num_envs, self.columns, frame_dim)
        """(N, H - 1 + T, F): each world's columns."""

    def set_zero_frame(self, frame: torch.Tensor) -> None:
        """What a cleared frame of the history is as stored (a normalized zero frame, where the stored
        histories are normalized)."""
        self.frames[0].copy_(frame)

    def add(self, step: int, history: torch.Tensor) -> None:
        if step == 0:
            self.by_world[:, :self.history_length].copy_(history)
        else:
            self.by_world[:, self.history_length - 1 + step].copy_(history[:, -1])

    def rows(self, samples: torch.Tensor, first_columns: torch.Tensor) -> torch.Tensor:
        """The (B, H) rows of the histories of flat (step * num_envs + world) samples."""
        steps, worlds = samples // self.num_envs, samples % self.num_envs
        return history_rows(first_columns, steps, worlds, self.history_length, self.columns)


class HistoryBuffer:
    """DAgger's aggregated dataset as frames: a ring of the newest env steps of every world (each step's
    newest frame and its per-sample fields, e.g. the labels), a sample's history H consecutive steps of
    its world, those before its episode's first frame the zero frame (the last row). It holds the newest
    `capacity` samples (rounded down to whole steps of every world) in 1 / H of the memory of the
    histories. Minibatches draw from all it holds uniformly: every held sample once, in random order,
    before any is drawn again."""

    def __init__(self, capacity: int, num_envs: int, history_length: int, frame_dim: int,
                 fields: dict[str, tuple[int, ...]], device: torch.device, window: int = 0):
        """`window`: > 0 for minibatches of whole windows of that many consecutive steps of a world
        (`window_index_batches`), 0 for minibatches of single samples."""
        if capacity < num_envs:
            raise ValueError(f"a buffer of {capacity} samples does not hold one step of {num_envs} worlds")
        self.num_envs, self.history_length, self.device = num_envs, history_length, device
        self.sample_steps = capacity // num_envs
        if window and self.sample_steps % window:
            raise ValueError(f"a buffer of whole windows holds a multiple of {window} steps of each world: give a "
                             f"capacity of a multiple of {window * num_envs} samples, not {capacity}")
        self.window = window
        self.steps = self.sample_steps + history_length - 1
        """Ring length in steps: the held samples' and the H - 1 frames before the oldest one."""
        self.frames = torch.zeros(self.steps * num_envs + 1, frame_dim, device=device)
        self.zero_row = self.steps * num_envs
        self.first = torch.zeros(self.steps, num_envs, dtype=torch.long, device=device)
        """Per slot: the time of the first frame of each world's episode at that step."""
        self.fields = dict(fields)
        self.data = {name: torch.zeros(self.steps, num_envs, *shape, device=device) for name, shape in fields.items()}
        self.time = 0
        """Steps added so far; step t is in slot t % steps."""
        self._time = torch.zeros((), dtype=torch.long, device=device)
        """`time` on the device, where `write` reads it (a captured step writes each replay to the next slot)."""
        self._first = torch.full((num_envs,), -(history_length - 1), dtype=torch.long, device=device)
        """Per world: the time of its episode's first frame (the env's history before the first step: -(H - 1))."""
        self._history = torch.arange(history_length, device=device)
        self._frames_by_slot = self.frames[:self.zero_row].view(self.steps, num_envs, frame_dim)

    @property
    def size(self) -> int:
        return min(self.time, self.sample_steps) * self.num_envs

    def add(self, history: torch.Tensor, started: torch.Tensor, **values: torch.Tensor) -> None:
        """One step of every world: its (N, H, F) history (the first step's older frames are stored too),
        whether its observation is a new episode's first (N,) and every declared field (N, *shape)."""
        self.write(history, started, **values)
        self.advance(history)

    def write(self, history: torch.Tensor, started: torch.Tensor, **values: torch.Tensor) -> None:
        """`add`'s device part: the step's newest frames, episode starts and fields into the slot of the
        device's count of steps, which it advances (what a captured rollout step replays)."""
        if values.keys() != self.fields.keys():
            raise ValueError(f"samples must give every field: {sorted(self.fields)}, got {sorted(values)}")
        slot = (self._time % self.steps).reshape(1)
        self._frames_by_slot.index_copy_(0, slot, history[:, -1].to(self.frames.dtype).unsqueeze(0))
        self._first.copy_(torch.where(started, self._time, self._first))
        self.first.index_copy_(0, slot, self._first.unsqueeze(0))
        for name, value in values.items():
            self.data[name].index_copy_(0, slot, value.to(self.data[name].dtype).unsqueeze(0))
        self._time += 1

    def advance(self, history: torch.Tensor) -> None:
        """`add`'s host part, after `write`: the host's count of steps and, at the first step, the env's
        history before it (times -(H - 1) .. -1)."""
        if self.time == 0:
            n = self.num_envs
            for k in range(self.history_length - 1):
                slot = (k - (self.history_length - 1)) % self.steps
                self.frames[slot * n:(slot + 1) * n].copy_(history[:, k])
        self.time += 1

    def rows(self, samples: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, H) rows of `frames` of the histories of held samples 0 .. size - 1 (0 the oldest), and their
        (B,) slots."""
        n = self.num_envs
        oldest = self.time - self.size // n
        times, worlds = oldest + samples // n, samples % n
        slots = times % self.steps
        frame_times = times[:, None] - (self.history_length - 1) + self._history
        rows = (frame_times % self.steps) * n + worlds[:, None]
        return torch.where(frame_times >= self.first[slots, worlds][:, None], rows, self.zero_row), slots * n + worlds

    def held(self, names: tuple[str, ...]) -> dict[str, torch.Tensor]:
        """Every held sample, oldest step first (world by world within a step): `history` and `names`."""
        rows, flat = self.rows(torch.arange(self.size, device=self.device))
        return self.gather(names, {"rows": rows, "flat": flat})

    def gather(self, names: tuple[str, ...], inputs: dict[str, torch.Tensor]) -> dict:
        """A batch from `index_batches`' indices: `history` (B, H, F), or `WorldHistories` of whole windows,
        and the fields in `names`."""
        if "frame_rows" in inputs:
            history = WorldHistories(self.frames[inputs["frame_rows"]], self.frames[self.zero_row], inputs["episodes"],
                                     inputs["cuts"], self.history_length)
        else:
            history = self.frames[inputs["rows"]]
        return {"history": history, **{k: self.data[k].flatten(0, 1)[inputs["flat"]] for k in names if k != "history"}}

    def index_batches(self, batch_size: int, count: int) -> Iterator[dict[str, torch.Tensor]]:
        """`count` minibatches' indices (`rows` of the histories' frames, `flat` of the fields) of
        `batch_size` held samples each (with a `window`: `window_index_batches`)."""
        if self.size == 0:
            raise RuntimeError("the aggregation buffer is empty: add samples before drawing minibatches")
        if self.window:
            yield from self.window_index_batches(batch_size // self.window, count)
            return
        needed = batch_size * count
        passes = -(-needed // self.size)
        order = torch.cat([torch.randperm(self.size, device=self.device) for _ in range(passes)])[:needed]
        for i in range(count):
            rows, flat = self.rows(order[i * batch_size:(i + 1) * batch_size])
            yield {"rows": rows, "flat": flat}

    def window_index_batches(self, windows_per_batch: int, count: int) -> Iterator[dict[str, torch.Tensor]]:
        """`count` minibatches of `windows_per_batch` (world, window) pairs, the held steps cut into windows
        of `window` steps from the oldest, drawn as `index_batches` draws samples: each batch's frame rows
        of its worlds' columns (the window's H - 1 + window steps), its samples' `flat` indices step-major,
        each step's episode within its window and the episodes' first columns (`WorldHistories`). Reads the
        most episodes a held window holds (one host read per update): a batch's shapes."""
        n, h, held = self.num_envs, self.history_length, self.size // self.num_envs
        if held % self.window or windows_per_batch < 1:
            raise ValueError(f"minibatches of whole windows of {self.window} steps need a buffer of whole windows "
                             f"(it holds {held} steps) and batches of at least one window")
        windows = held // self.window
        oldest = self.time - held
        first = self.first[(oldest + torch.arange(held, device=self.device)) % self.steps].view(windows, self.window, n)
        start = oldest - (h - 1) + self.window * torch.arange(windows, device=self.device)  # time of column 0
        # an episode begun before a window's first column holds all its columns: its cut is 0
        episodes, cuts = episodes_and_cuts((first - start[:, None, None]).clamp(min=0))  # (windows, window | K, N)
        pairs = windows * n
        needed = windows_per_batch * count
        order = torch.cat([torch.randperm(pairs, device=self.device) for _ in range(-(-needed // pairs))])[:needed]
        columns = torch.arange(h - 1 + self.window, device=self.device)
        for i in range(count):
            pair = order[i * windows_per_batch:(i + 1) * windows_per_batch]
            window, worlds = pair // n, pair % n
            rows = ((start[window, None] + columns) % self.steps) * n + worlds[:, None]  # (B, columns)
            yield {"frame_rows": rows, "flat": rows[:, h - 1:].T.flatten(), "episodes": episodes[window, :, worlds].T,
                   "cuts": cuts[window, :, worlds].T}

    def minibatches(self, names: tuple[str, ...], batch_size: int, count: int) -> Iterator[dict[str, torch.Tensor]]:
        """`count` minibatches of `batch_size` samples: `history` (B, H, F) and the fields in `names`."""
        for inputs in self.index_batches(batch_size, count):
            yield self.gather(names, inputs)
