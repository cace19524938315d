"""Counter-based random numbers: a draw is a hash of (seed, stream, counter, world, index).

Stateless, so a kernel stays a pure function of its inputs: the same seed and counter give the same
numbers on `cpu` and `cuda`, in any launch order, and `tests/reference.py` reproduces them in NumPy.
The counter is a device array that the env advances inside its captured graph.
"""

import warp as wp

# one stream per consumer, so that no two kernels ever share draws
STREAM_PLACEMENT = 1
STREAM_INIT_STATE = 2
STREAM_COMMANDS = 3
STREAM_PUSH = 4
STREAM_BALL_PUSH = 5
STREAM_BALL_REPLACE = 6
STREAM_PERCEPTION = 7
STREAM_WORLD_PARAMS = 8
STREAM_MODEL = 9


# typed constants: a bare literal above 2^31 would be emitted as a (wrapped) int32
_PCG_MUL = wp.constant(wp.uint32(747796405))
_PCG_INC = wp.constant(wp.uint32(2891336453))
_PCG_OUT = wp.constant(wp.uint32(277803737))


@wp.func
def pcg(x: wp.uint32) -> wp.uint32:
    """PCG hash (Jarzynski & Olano 2020), as Warp's own rand_pcg."""
    b = x * _PCG_MUL + _PCG_INC
    c = ((b >> ((b >> wp.uint32(28)) + wp.uint32(4))) ^ b) * _PCG_OUT
    return (c >> wp.uint32(22)) ^ c


@wp.func
def rng_key(seed: int, stream: int, counter: int, world: int) -> wp.uint32:
    k = pcg(wp.uint32(seed) + pcg(wp.uint32(stream)))
    k = pcg(k + wp.uint32(counter))
    return pcg(k + wp.uint32(world))


@wp.func
def uniform(key: wp.uint32, index: int) -> float:
    """U[0, 1) in steps of 2^-24."""
    return float(pcg(key + pcg(wp.uint32(index))) >> wp.uint32(8)) * (1.0 / 16777216.0)


@wp.func
def uniform_range(key: wp.uint32, index: int, lo: float, hi: float) -> float:
    return lo + (hi - lo) * uniform(key, index)


@wp.func
def normal(key: wp.uint32, index: int) -> float:
    """N(0, 1) by Box-Muller from the uniform draws 2*index and 2*index + 1 (callers keep index ranges apart)."""
    u1 = uniform(key, 2 * index) + 5.96e-8
    u2 = uniform(key, 2 * index + 1)
    return wp.sqrt(-2.0 * wp.log(u1)) * wp.cos(6.283185307179586 * u2)
