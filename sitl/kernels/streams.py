"""Counter-based random streams, in plain integer arithmetic that CPython and numba agree on.

A draw is a pure function of (key, measurement index n, draw index j): no generator state,
so a run's noise does not depend on what else runs in its process, batch or worker, nor on
the order lanes are visited. The key is two 32-bit words of the SHA-256 of a label
(``stream_key``), e.g. ``navigation:<seed>`` for the navigation model of a run with that seed.

The mixing function is Wellons' ``lowbias32`` finaliser (a bijection on 32-bit words with
good avalanche). Every intermediate is a non-negative integer below 2^32 except the products,
which are below 2^64 and are masked to their low 32 bits at once: in numba's int64 the
product wraps modulo 2^64 (two's complement), which leaves those low 32 bits exact, so both
paths compute the same integers. A measurement's base word is two rounds over (n, key); draw
j mixes the base with the Weyl sequence j * 0x9E3779B9 + 0x7F4A7C15 once. A 32-bit word w
becomes the double (w + 0.5) 2^-32 in (0, 1) (exact in both paths).

Uniform points in a ball are drawn by rejection from the cube (3 draws per try, at most 64
tries: the chance of 64 rejections is below 1e-20, and the centre is returned then), unit
directions by rejection in the ball and normalisation: only +, *, / and sqrt, correctly
rounded in IEEE arithmetic, so the compiled and the interpreted draws are the same bits.

Draw indices: the navigation's attitude error phi uses j = 0 ..., its rate error chi
j = 192 ... (64 tries of 3 each: the two never overlap).
"""

from __future__ import annotations

import hashlib
import math

M32 = 0xFFFFFFFF
#: 2^-32: a 32-bit word to a double in (0, 1).
_INV32 = 2.3283064365386963e-10
#: Draw index of the second vector of a measurement (after 64 tries of 3 draws).
J_SECOND = 192

NAV_NONE, NAV_RANDOM, NAV_BIAS = 0, 1, 2


def stream_key(label: str) -> tuple[int, int]:
    """The two 32-bit key words of a stream label (SHA-256, big-endian)."""
    d = hashlib.sha256(label.encode()).digest()
    return int.from_bytes(d[0:4], "big"), int.from_bytes(d[4:8], "big")


def mix32(x: int) -> int:
    """lowbias32 (Wellons): a bijection on 32-bit words."""
    x ^= x >> 16
    x = (x * 0x7FEB352D) & M32
    x ^= x >> 15
    x = (x * 0x846CA68B) & M32
    x ^= x >> 16
    return x


def base_word(k0: int, k1: int, n: int) -> int:
    """The base word of measurement n (0 <= n < 2^32) of the stream with key (k0, k1)."""
    return mix32(mix32((n & M32) ^ k0) ^ k1)


def unit(base: int, j: int) -> float:
    """Draw j (0 <= j < 2^31) of a measurement with base word ``base``: a double in (0, 1)."""
    x = base ^ ((j * 0x9E3779B9 + 0x7F4A7C15) & M32)
    x ^= x >> 16  # mix32, written out (one call less per draw in CPython)
    x = (x * 0x7FEB352D) & M32
    x ^= x >> 15
    x = (x * 0x846CA68B) & M32
    x ^= x >> 16
    return (x + 0.5) * _INV32


def cube(base: int, j: int) -> tuple[float, float, float, bool]:
    """The point of draws j, j + 1, j + 2 of base, uniform in the cube [-1, 1]^3, and whether
    it lies in the unit ball (a rejection try)."""
    x = 2.0 * unit(base, j) - 1.0
    y = 2.0 * unit(base, j + 1) - 1.0
    z = 2.0 * unit(base, j + 2) - 1.0
    return x, y, z, x * x + y * y + z * z <= 1.0


def in_ball3(base: int, j0: int, radius: float) -> tuple[float, float, float, bool]:
    """in_ball's first three tries (draws j0 .. j0 + 8): the first that lies in the unit ball,
    scaled by radius, and whether one did (False: all three rejected, 11 %, and the point is
    not used)."""
    # The three tries at once, the first accepted one picked by 0 / 1 weights: no branch on
    # each try's coin flip (a rejection has probability 1 - pi/6 = 0.48), which the compiled
    # loop would mispredict half the time, and the compiled lanes vectorise. Exact: one
    # weight is 1.0, the others 0.0, and x + 0 * y == x for the finite, nonzero or +0.0
    # coordinates here.
    x0, y0, z0, a0 = cube(base, j0)
    x1, y1, z1, a1 = cube(base, j0 + 3)
    x2, y2, z2, a2 = cube(base, j0 + 6)
    m0 = a0 * 1.0
    n0 = 1.0 - m0
    m1 = n0 * (a1 * 1.0)
    n1 = n0 - m1
    m2 = n1 * (a2 * 1.0)
    return (radius * (m0 * x0 + m1 * x1 + m2 * x2), radius * (m0 * y0 + m1 * y1 + m2 * y2),
            radius * (m0 * z0 + m1 * z1 + m2 * z2), n1 - m2 == 0.0)


def in_ball(base: int, j0: int, radius: float) -> tuple[float, float, float]:
    """A point uniform in the ball |x| <= radius, from draws j0, j0 + 1, ... of base: the
    first of the tries t = 0, 1, ... (draws j0 + 3 t ...) that lies in the unit ball."""
    x, y, z, ok = in_ball3(base, j0, radius)
    if ok:
        return (x, y, z)
    return in_ball_rest(base, j0, radius)


def in_ball_rest(base: int, j0: int, radius: float) -> tuple[float, float, float]:
    """in_ball after its first three tries were all rejected: tries 3, 4, ... (64 in all)."""
    for t in range(3, 64):
        x, y, z, inside = cube(base, j0 + 3 * t)
        if inside:
            return (radius * x, radius * y, radius * z)
    return (0.0, 0.0, 0.0)  # probability below 1e-20


def direction(base: int, j0: int) -> tuple[float, float, float]:
    """A unit vector uniform on the sphere, from draws j0, j0 + 1, ... of base."""
    for t in range(64):
        j = j0 + 3 * t
        x = 2.0 * unit(base, j) - 1.0
        y = 2.0 * unit(base, j + 1) - 1.0
        z = 2.0 * unit(base, j + 2) - 1.0
        r2 = x * x + y * y + z * z
        if 1e-12 < r2 <= 1.0:
            r = math.sqrt(r2)
            return (x / r, y / r, z / r)
    return (1.0, 0.0, 0.0)  # probability below 1e-20


def nav_errors(kind: int, k0: int, k1: int, n: int, kappa_max: float, chi_max: float
               ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The navigation errors (phi rad, chi rad/s) of measurement n (4.2)-(4.5): for
    NAV_RANDOM fresh points uniform in the balls |phi| <= kappa_max, |chi| <= chi_max; for
    NAV_BIAS the same at every n, |phi| = kappa_max and |chi| = chi_max along the stream's
    directions of measurement 0; zero otherwise."""
    if kind == NAV_RANDOM:
        b = base_word(k0, k1, n)
        return in_ball(b, 0, kappa_max), in_ball(b, J_SECOND, chi_max)
    if kind == NAV_BIAS:
        b = base_word(k0, k1, 0)
        d = direction(b, 0)
        e = direction(b, J_SECOND)
        return ((kappa_max * d[0], kappa_max * d[1], kappa_max * d[2]),
                (chi_max * e[0], chi_max * e[1], chi_max * e[2]))
    return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)


#: The functions the kernels compile (sitl.kernels.compiled registers each with numba).
KERNELS = (mix32, base_word, unit, cube, in_ball3, in_ball, in_ball_rest, direction, nav_errors)
