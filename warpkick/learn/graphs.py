"""Steps of an update or a rollout as CUDA graph replays (`runner.update_graphs`, `runner.rollout_graphs`).

A minibatch's step (its gather, forward, backward, clip and Adam step) is a few hundred small kernels,
and dispatching them from Python takes several times their GPU time; so is a rollout step's acting
(normalizer, networks, sampling) and storing. Each distinct step (`key`: a critic warm-up's or a full
one, a rollout's step index; and its inputs' shapes) runs eagerly twice (the optimizer's state and the libraries' workspaces
are made), is then captured, and every later step of that key copies its `inputs` (a minibatch's
indices) into the graph's own and replays it; its `fixed` inputs (the env's views, another step's
outputs) it reads where they are, so a replay refuses ones at another address. Whatever else a step
reads must live at a fixed address too: the storage's fields, the learners' rate and coefficients,
beta and the buffer's slot are updated in place, never re-assigned, and nothing of the host (a Python
counter, a branch) may change between a key's replays. A step's outputs are its graph's tensors,
overwritten by the next replay of its key. A step draws no random numbers itself: `draws` refills a
tensor of its own eagerly before each step, which the step reads as a fixed input (on an H200 with
torch 2.11, rollout steps that sampled from torch's generator inside the capture invalidated it, while the
same steps reading their draws captured and matched eager ones: tests/test_graphs.py, 2026-12-25; torch
allocates a generator's capture state at its first draw inside a capture, on the default stream, which
pytorch/pytorch#193993 reports invalidating captures). Eager and captured steps therefore draw the same
numbers from the same seed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Hashable, Mapping
from typing import Any, Literal

import torch

from warpkick.common import distributed

EAGER_STEPS = 2
"""Eager steps of a key before it is captured."""


def _addresses(tensors: Mapping[str, torch.Tensor]) -> dict[str, tuple]:
    return {name: (t.data_ptr(), t.dtype, tuple(t.shape), t.stride()) for name, t in tensors.items()}


@dataclasses.dataclass
class _Step:
    inputs: dict[str, torch.Tensor]
    eager_steps: int = 0
    graph: torch.cuda.CUDAGraph | None = None
    output: Any = None
    fixed: dict[str, tuple] = dataclasses.field(default_factory=dict)
    """Where the fixed inputs the graph reads were at its capture."""


class GraphedSteps:
    """Runs `step(inputs | fixed)` for each minibatch or rollout step: eagerly on a CPU (or with `enabled`
    False, or several ranks), as replays of one captured CUDA graph per key on a GPU."""

    def __init__(self, device: torch.device, enabled: bool = True):
        self.device = device
        self.enabled = enabled and device.type == "cuda" and not distributed.active()
        self._steps: dict[Hashable, _Step] = {}
        self._accumulators: dict[tuple, tuple[torch.Tensor, torch.Tensor]] = {}
        self._draws: dict[str, torch.Tensor] = {}

    @property
    def captured(self) -> int:
        """How many keys run as graph replays now."""
        return sum(entry.graph is not None for entry in self._steps.values())

    def accumulators(self, key: Hashable, parts: int) -> tuple[torch.Tensor, torch.Tensor]:
        """An update's running sums of its `parts` logged values and whether every step was finite, zeroed:
        the same tensors every update, as the captured steps add into them."""
        totals, finite = self._accumulators.setdefault((key, parts), (
            torch.zeros(parts, device=self.device), torch.ones((), dtype=torch.bool, device=self.device)))
        totals.zero_()
        finite.fill_(True)
        return totals, finite

    def draws(self, name: str, shape: tuple[int, ...], law: Literal["normal", "uniform"] = "normal") -> torch.Tensor:
        """The tensor `name` (the same one every call) refilled with fresh draws from torch's generator:
        standard normal or uniform on [0, 1), for a step to read as a fixed input."""
        drawn = self._draws.get(name)
        if drawn is None or tuple(drawn.shape) != tuple(shape):
            drawn = self._draws[name] = torch.empty(shape, device=self.device)
        return {"normal": drawn.normal_, "uniform": drawn.uniform_}[law]()

    def run(self, key: Hashable, step: Callable[[dict[str, torch.Tensor]], Any],
            inputs: Mapping[str, torch.Tensor] | None = None, fixed: Mapping[str, torch.Tensor] | None = None) -> Any:
        """`step`'s output on `inputs` (copied into the key's own tensors) and `fixed` (read where they are)."""
        inputs, fixed = inputs or {}, fixed or {}
        if not self.enabled:
            return step({**inputs, **fixed})
        key = (key, tuple((name, tuple(value.shape)) for name, value in inputs.items()))  # a shape: another graph
        entry = self._steps.get(key)
        if entry is None:
            entry = self._steps[key] = _Step({name: value.clone() for name, value in inputs.items()})
        for name, value in inputs.items():
            entry.inputs[name].copy_(value)
        if entry.graph is not None:
            if _addresses(fixed) != entry.fixed:
                moved = sorted(n for n, a in _addresses(fixed).items() if entry.fixed.get(n) != a)
                raise ValueError(f"the captured step {key!r} reads its fixed inputs where they were at its capture, "
                                 f"and {moved or sorted(entry.fixed)} are elsewhere now: give it the same tensors "
                                 "every step (overwritten in place), or run without CUDA graphs")
            entry.graph.replay()
            return entry.output
        arguments = {**entry.inputs, **fixed}
        if entry.eager_steps < EAGER_STEPS:
            side = torch.cuda.Stream(self.device)
            side.wait_stream(torch.cuda.current_stream(self.device))
            with torch.cuda.stream(side):
                output = step(arguments)
            torch.cuda.current_stream(self.device).wait_stream(side)
            entry.eager_steps += 1
            return output
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            entry.output = step(arguments)
        entry.graph, entry.fixed = graph, _addresses(fixed)
        graph.replay()
        return entry.output
