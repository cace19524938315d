"""The CPU runtime for the robot (student policy, learned odometry, perception transform, control loop,
sim-to-sim and SDK backends). Nothing is implemented here yet; see DESIGN.md's Deploy section."""
