"""warpkick: a Booster T1 soccer striker trained on mujoco-warp with Warp kernels and PyTorch."""

NO_DRIVER = "Could not find or load the NVIDIA CUDA driver"
"""The line Warp's native runtime writes to stderr at start-up on a machine without an NVIDIA driver."""


def quiet_warp() -> None:
    """Hide Warp's start-up banner and its line per loaded kernel module (hundreds on a first run,
    when they compile for tens of seconds), and start Warp here without the line its native runtime
    prints on a machine with no NVIDIA driver (it began every command on a CPU; a CPU is a supported
    device, not a fault). Everything else Warp writes, warnings and errors, still shows."""
    import os
    import sys
    import tempfile

    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    sys.stderr.flush()
    with tempfile.TemporaryFile() as captured:
        saved = os.dup(2)
        os.dup2(captured.fileno(), 2)  # the native runtime writes to the file descriptor, not to sys.stderr
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        lines = captured.read().decode(errors="replace").splitlines(keepends=True)
    sys.stderr.write("".join(line for line in lines if NO_DRIVER not in line))
