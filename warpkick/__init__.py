"""warpkick: a Booster T1 soccer striker trained on mujoco-warp with Warp kernels and PyTorch."""


def quiet_warp() -> None:
    """Hide Warp's start-up banner and its line per loaded kernel module (hundreds on a first run,
    when they compile for tens of seconds); warnings and errors still show."""
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
