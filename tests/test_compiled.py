"""`runner.compile_networks`: the blocks compiled are each network's outermost nn.Sequential ones, and a
compiled update moves the weights as the eager one does, the checkpoint's keys unchanged."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from warpkick.common.modules import StudentActorCritic, Student
from warpkick.config import StudentConfig
from warpkick.learn.compiled import compile_networks, outer_sequentials

from test_warm_start import ppo, rollout_and_update

H, F = 50, 12


def student_actor_critic() -> StudentActorCritic:
    torch.manual_seed(0)
    return StudentActorCritic(Student(F, H, 4, StudentConfig(frame_embedding=8, conv_channels=(8, 8, 8),
                                                             hidden=(16,), latent_dim=8)), 10, (16,))


def test_the_outermost_sequential_blocks_are_the_ones_compiled():
    network = student_actor_critic()
    student = network.student
    assert outer_sequentials(network) == [student.embed, student.conv, student.mlp, network.critic]
    assert all(isinstance(block, nn.Sequential) for block in outer_sequentials(network))
    mlp = nn.Sequential(nn.Linear(2, 2), nn.Sequential(nn.ELU()))
    assert outer_sequentials(mlp) == [mlp]


@pytest.mark.slow
def test_a_compiled_update_moves_the_weights_as_the_eager_one_and_keeps_the_checkpoint_keys():
    eager, compiled = ppo(), ppo()
    assert compile_networks(compiled.trained_networks()) == 2  # the actor and the critic MLPs
    for seed in range(2):
        for learner in (eager, compiled):
            torch.manual_seed(seed)  # the same exploration noise
            rollout_and_update(learner, seed)
    assert compiled.state_dict()["policy"].keys() == eager.state_dict()["policy"].keys()
    for name, weight in eager.state_dict()["policy"].items():
        torch.testing.assert_close(compiled.state_dict()["policy"][name], weight, rtol=1e-4, atol=1e-5)
    network, reference = student_actor_critic(), student_actor_critic()
    compile_networks((network,))
    history = torch.randn(32, H, F)
    for model in (network, reference):
        model.student(history).square().sum().backward()
    for (name, p), q in zip(network.named_parameters(), reference.parameters()):
        if q.grad is not None:
            torch.testing.assert_close(p.grad, q.grad, rtol=1e-4, atol=1e-5, msg=name)
