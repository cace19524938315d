"""The trained networks compiled by torch.compile (`runner.compile_networks`).

Between the matrix products of an update most of the GPU time goes to small elementwise and reduction
kernels (bias adds, ELUs and their gradients, casts under autocast; benchmarks/RESULTS.md), each a
pass over the minibatch's activations. Inductor fuses them into few kernels. Each of a network's outermost
`nn.Sequential` blocks (an MLP, the student's frame embedding and Conv1d stack) is compiled in place
(`nn.Module.compile`): its parameters, and so the checkpoints, stay as they are. The first calls of each
shape and grad mode compile (tens of seconds); the update's CUDA graphs are captured after its eager
steps (`learn.graphs`), so no compilation runs inside a capture.
"""

from __future__ import annotations

from torch import nn


def outer_sequentials(network: nn.Module) -> list[nn.Sequential]:
    """The network's `nn.Sequential` blocks that no other one holds (the network itself, if it is one)."""
    if isinstance(network, nn.Sequential):
        return [network]
    return [block for child in network.children() for block in outer_sequentials(child)]


def compile_networks(networks: tuple[nn.Module, ...]) -> int:
    """Compile the networks' outermost `nn.Sequential` blocks in place; returns how many."""
    blocks = [block for network in networks for block in outer_sequentials(network)]
    for block in blocks:
        block.compile()
    return len(blocks)
