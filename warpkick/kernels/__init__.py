"""Batched Warp kernels over (nworld, ...) arrays: pure functions of their inputs, no mujoco, no torch.

Each module is one concern (control, state, contacts, commands, rewards, perception, ball,
observations, randomization) and has a NumPy reference test in `tests/`.
"""
