"""Rollout storage on the learner's device with named fields, and generalized advantage estimation.

An algorithm declares the fields it keeps, by name and per-env shape: the observation groups its
networks read (`teacher`, `history`, ...), actions and their statistics, rewards, dones, and whatever
else it learns from (a DAgger student: the teacher's actions; N-P3O: costs and cost values). Each
field is a (num_steps, num_envs, *shape) tensor, filled one step at a time.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch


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
    def __init__(self, num_steps: int, num_envs: int, fields: dict[str, tuple[int, ...]], device: torch.device):
        self.num_steps, self.num_envs, self.device = num_steps, num_envs, device
        self.fields = dict(fields)
        self.data = {name: torch.zeros(num_steps, num_envs, *shape, device=device) for name, shape in fields.items()}
        self.step = 0

    def __getitem__(self, name: str) -> torch.Tensor:
        return self.data[name]

    def add(self, **values: torch.Tensor) -> None:
        """One step of every declared field."""
        if self.step >= self.num_steps:
            raise RuntimeError("rollout storage is full: call clear() after each update")
        if values.keys() != self.fields.keys():
            raise ValueError(f"a step must give every field: {sorted(self.fields)}, got {sorted(values)}")
        for name, value in values.items():
            self.data[name][self.step].copy_(value)
        self.step += 1

    def clear(self) -> None:
        self.step = 0

    def compute_returns(self, last_values: torch.Tensor, gamma: float, lam: float, normalize: bool,
                        rewards: str = "rewards", values: str = "values", out: str = "") -> None:
        """`<out>returns` and `<out>advantages` from the `rewards` and `values` fields (N-P3O computes its
        cost returns the same way, with out="cost_")."""
        returns, advantages = gae(self.data[rewards], self.data[values], self.data["dones"], last_values, gamma, lam)
        if normalize:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        self.data[f"{out}returns"], self.data[f"{out}advantages"] = returns, advantages

    def minibatches(self, names: tuple[str, ...], num_mini_batches: int,
                    num_epochs: int) -> Iterator[dict[str, torch.Tensor]]:
        """`num_epochs` random permutations of the steps, each cut into `num_mini_batches` batches of `names`."""
        batch = self.num_steps * self.num_envs
        size = batch // num_mini_batches
        flat = {k: self.data[k].flatten(0, 1) for k in names}
        for _ in range(num_epochs):
            perm = torch.randperm(batch, device=self.device)
            for i in range(num_mini_batches):
                idx = perm[i * size:(i + 1) * size]
                yield {k: v[idx] for k, v in flat.items()}


class AggregationBuffer:
    """DAgger's aggregated dataset on the learner's device: named fields of the newest `capacity`
    samples (a ring: once full, each new sample replaces the oldest one), and minibatches drawn from
    all it holds, uniformly: every held sample once, in random order, before any is drawn again."""

    def __init__(self, capacity: int, fields: dict[str, tuple[int, ...]], device: torch.device):
        self.capacity, self.device = capacity, device
        self.fields = dict(fields)
        self.data = {name: torch.zeros(capacity, *shape, device=device) for name, shape in fields.items()}
        self.size = 0
        self.head = 0
        self._offsets = torch.zeros(0, dtype=torch.long, device=device)

    def __getitem__(self, name: str) -> torch.Tensor:
        return self.data[name][:self.size]

    def add(self, **values: torch.Tensor) -> None:
        """A batch of samples of every declared field, each (n, *shape)."""
        if values.keys() != self.fields.keys():
            raise ValueError(f"samples must give every field: {sorted(self.fields)}, got {sorted(values)}")
        n = next(iter(values.values())).shape[0]
        if n > self.capacity:
            raise ValueError(f"{n} samples do not fit a buffer of {self.capacity}")
        if len(self._offsets) != n:
            self._offsets = torch.arange(n, device=self.device)
        slots = (self._offsets + self.head) % self.capacity
        for name, value in values.items():
            self.data[name].index_copy_(0, slots, value)
        self.head = (self.head + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def minibatches(self, names: tuple[str, ...], batch_size: int, count: int) -> Iterator[dict[str, torch.Tensor]]:
        """`count` minibatches of `batch_size` samples: the held samples in random orders, one after another."""
        if self.size == 0:
            raise RuntimeError("the aggregation buffer is empty: add samples before drawing minibatches")
        needed = batch_size * count
        passes = -(-needed // self.size)
        order = torch.cat([torch.randperm(self.size, device=self.device) for _ in range(passes)])[:needed]
        for i in range(count):
            idx = order[i * batch_size:(i + 1) * batch_size]
            yield {k: self.data[k][idx] for k in names}
