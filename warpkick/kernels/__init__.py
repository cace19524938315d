"""Batched Warp kernels over (nworld, ...) arrays: pure functions of their inputs, no mujoco, no torch.

Each module is one concern (control, state, contacts, commands, rewards, perception, ball,
observations, randomization, episode, evaluation) and has a NumPy reference test in `tests/`; its
launchers sit below its kernels and take the state groups of `types.py` (mujoco_warp's layout).
"""
