"""Learned leg-inertial odometry (paper: Odometry System): a network on the last 50 frames of gravity,
gyro, joint positions and velocities predicts the trunk's SE(2) pose change; composed every tick
from a known start, it gives the goal estimate the student observes.

`se2` (pose algebra), `model` (features, network, losses, export), `data` (chase and kick rollouts in C MuJoCo),
`train` (training, evaluation, plot), `tracker` (the runtime's goal input); CLI in `__main__`.
"""
