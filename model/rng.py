"""Counter-based random numbers shared by the Python model and the native FMUs.

The FOG noise model draws its Gaussian deviates from this generator so that the
Python model, the Python (pythonfmu) FMU and the native C FMU produce the same
samples for the same seed, whatever block sizes or communication steps are used.

Generator
    Philox4x64-10 [1]: a keyed bijection of a 256-bit counter to four 64-bit
    words (ten rounds, multipliers ``0xD2E7470EE14C6C93``, ``0xCA5A826395121157``,
    Weyl key increments ``0x9E3779B97F4A7C15``, ``0xBB67AE8584CAA73B``).  It is the
    generator of numpy's ``numpy.random.Philox``; the tests check the raw words
    against it.
Key
    ``(seed, KEY_TAG)`` for an integer seed ``0 <= seed < 2**64``.
Layout
    The normal deviate number ``s`` (a *stream*: one noise term of one axis) at
    index ``k`` (the sample index since power-on) in domain ``d`` (``SAMPLE`` for
    per-sample draws, ``POWER_ON`` for the draws made once at power-on) is made
    from word ``s % 4`` of the block at counter ``(k, s // 4, d, 0)``.  When the
    ziggurat rejects that word, further words come, four at a time, from the
    counters ``(k, s, d + 2, 1)``, ``(k, s, d + 2, 2)``, ...  A deviate therefore
    depends only on ``(seed, d, k, s)``: blocks of any length, any order and any
    subset of streams give the same values.
Normal deviates
    A 256-layer ziggurat [2] on ``f(x) = exp(-x^2 / 2)``: layer ``i`` (the low 8
    bits of a word) is the rectangle ``[0, x_i] x [f(x_i), f(x_{i+1})]`` of area
    ``v`` (layer 0 is the base strip ``[0, x_0] x [0, f(r)]`` with
    ``x_0 = v / f(r)``, the tail beyond ``r`` folded in), bit 8 is the sign and
    the top 53 bits ``j`` give ``x = j 2^-53 x_i``.  ``x < x_{i+1}`` is accepted at
    once (99 % of the draws); otherwise the base layer samples the tail by
    Marsaglia's method [3] and the other layers test the wedge against
    ``exp(-x^2 / 2)``.  ``r = 3.654152885361009`` and
    ``v = r f(r) + int_r^inf f = 0.004928673233974658`` close the recurrence
    ``x_{i+1} = sqrt(-2 ln(f(x_i) + v / x_i))`` at ``x_256 = 0`` (found by
    bisection on the closure condition; the residual is 3e-15).

The kernels are compiled with numba when it is importable (``HAVE_NUMBA``);
without it the same functions run as plain Python on numpy ``uint64`` scalars,
with identical numbers (slowly).

References
----------
.. [1] J. K. Salmon, M. A. Moraes, R. O. Dror, D. E. Shaw, "Parallel random
   numbers: as easy as 1, 2, 3", Proc. SC11 (2011), doi:10.1145/2063384.2063405.
.. [2] G. Marsaglia, W. W. Tsang, "The ziggurat method for generating random
   variables", J. Stat. Softw. 5(8) (2000), doi:10.18637/jss.v005.i08.
.. [3] G. Marsaglia, "Generating a variable from the tail of the normal
   distribution", Technometrics 6(1) (1964) 101-102.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from fogcompass.model._numba import HAVE_NUMBA, jit

__all__ = [
    "HAVE_NUMBA",
    "KEY_TAG",
    "SAMPLE",
    "POWER_ON",
    "ZIGGURAT_R",
    "ZIGGURAT_V",
    "ZIGGURAT_X",
    "ZIGGURAT_F",
    "philox4x64",
    "seed_key",
    "normals",
    "CounterRng",
]


#: second key word: "fogcompa" in ASCII (the first key word is the seed)
KEY_TAG = 0x666F67636F6D7061
#: counter domain of the per-sample draws
SAMPLE = 0
#: counter domain of the power-on draws
POWER_ON = 1

_M0 = np.uint64(0xD2E7470EE14C6C93)
_M1 = np.uint64(0xCA5A826395121157)
_W0 = np.uint64(0x9E3779B97F4A7C15)
_W1 = np.uint64(0xBB67AE8584CAA73B)
_LO32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_S11 = np.uint64(11)
_S8 = np.uint64(8)
_ONE = np.uint64(1)
_TWO = np.uint64(2)
_FOUR = np.uint64(4)
_ZERO = np.uint64(0)
_LAYER_MASK = np.uint64(0xFF)
_THREE = np.uint64(3)
_TWO_M53 = 2.0 ** -53

ZIGGURAT_R = 3.654152885361009
ZIGGURAT_V = 0.004928673233974658
_LAYERS = 256


def _tables():
    x = np.empty(_LAYERS + 1)
    f = np.empty(_LAYERS + 1)
    r, v = ZIGGURAT_R, ZIGGURAT_V
    x[0] = v / math.exp(-0.5 * r * r)
    f[0] = 0.0
    x[1] = r
    f[1] = math.exp(-0.5 * r * r)
    for i in range(1, _LAYERS - 1):
        y = f[i] + v / x[i]
        x[i + 1] = math.sqrt(-2.0 * math.log(y))
        f[i + 1] = y
    x[_LAYERS] = 0.0
    f[_LAYERS] = 1.0
    return x, f


#: layer edges x_0 .. x_256 (x_0 the base pseudo-width, x_1 = r, x_256 = 0)
ZIGGURAT_X, ZIGGURAT_F = _tables()
#: f(x_i); f_0 = 0 (bottom of the base strip), f_256 = 1
ZIGGURAT_F.setflags(write=False)
ZIGGURAT_X.setflags(write=False)



@jit
def _mulhilo(a, b):
    lo = a * b
    a0 = a & _LO32
    a1 = a >> _S32
    b0 = b & _LO32
    b1 = b >> _S32
    t = a1 * b0 + ((a0 * b0) >> _S32)
    w1 = (t & _LO32) + a0 * b1
    hi = a1 * b1 + (t >> _S32) + (w1 >> _S32)
    return hi, lo


@jit
def _philox(c0, c1, c2, c3, k0, k1):
    for rnd in range(10):
        if rnd > 0:
            k0 = k0 + _W0
            k1 = k1 + _W1
        hi0, lo0 = _mulhilo(_M0, c0)
        hi1, lo1 = _mulhilo(_M1, c2)
        c0, c1, c2, c3 = hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0
    return c0, c1, c2, c3


@jit
def _word(c0, c1, c2, c3, k0, k1, index):
    w0, w1, w2, w3 = _philox(c0, c1, c2, c3, k0, k1)
    if index == 0:
        return w0
    if index == 1:
        return w1
    if index == 2:
        return w2
    return w3


def _jit_inline(func):
    return jit(func, inline=True)


@jit
def _normal_slow(word, k, s, d, k0, k1, xt, ft):
    """The deviate of (d, k, s) given its first word, when that word is not accepted at once.

    Further words come from the retry blocks (k, s, d + 2, attempt), four per block.
    """
    attempt = _ZERO
    used = 4  # words of the current retry block consumed (4: fetch a new block)
    w = word
    while True:
        i = int(w & _LAYER_MASK)
        negative = ((w >> _S8) & _ONE) == _ONE
        x = float(w >> _S11) * _TWO_M53 * xt[i]
        if x < xt[i + 1]:
            return -x if negative else x
        if used == 4:
            attempt = attempt + _ONE
            used = 0
        u = _word(k, s, d + _TWO, attempt, k0, k1, used)
        used += 1
        if i == 0:
            # tail beyond r (Marsaglia 1964): x = -ln(U1) / r, y = -ln(U2), accept if 2 y > x^2
            while True:
                u1 = (float(u >> _S11) + 1.0) * _TWO_M53
                if used == 4:
                    attempt = attempt + _ONE
                    used = 0
                u2w = _word(k, s, d + _TWO, attempt, k0, k1, used)
                used += 1
                u2 = (float(u2w >> _S11) + 1.0) * _TWO_M53
                xx = -math.log(u1) / xt[1]
                yy = -math.log(u2)
                if 2.0 * yy > xx * xx:
                    val = xt[1] + xx
                    return -val if negative else val
                if used == 4:
                    attempt = attempt + _ONE
                    used = 0
                u = _word(k, s, d + _TWO, attempt, k0, k1, used)
                used += 1
        # wedge of layer i: a uniform height in [f_i, f_{i+1}) against f(x)
        y = ft[i] + float(u >> _S11) * _TWO_M53 * (ft[i + 1] - ft[i])
        if y < math.exp(-0.5 * x * x):
            return -x if negative else x
        if used == 4:
            attempt = attempt + _ONE
            used = 0
        w = _word(k, s, d + _TWO, attempt, k0, k1, used)
        used += 1


@_jit_inline
def _normal_fast(word, xt):
    """The deviate of a word accepted at once, else NaN (then :func:`_normal_slow` decides)."""
    i = int(word & _LAYER_MASK)
    x = float(word >> _S11) * _TWO_M53 * xt[i]
    if x < xt[i + 1]:
        if ((word >> _S8) & _ONE) == _ONE:
            return -x
        return x
    return np.nan


@jit
def _normals_kernel(k0, k1, domain, index0, count, s_lo, s_hi, xt, ft, out):
    """out[t, s - s_lo] = deviate (domain, index0 + t, s) for the streams s_lo <= s < s_hi.

    Two passes: the words accepted at once (99 %), then the rest -- a loop without the
    rare slow path is several times faster.
    """
    d = np.uint64(domain)
    width = s_hi - s_lo
    g_lo = s_lo >> 2
    g_hi = (s_hi + 3) >> 2
    slow = 0
    for t in range(count):
        k = np.uint64(index0 + t)
        for g in range(g_lo, g_hi):
            w0, w1, w2, w3 = _philox(k, np.uint64(g), d, _ZERO, k0, k1)
            base = 4 * g - s_lo
            if 0 <= base < width:
                v = _normal_fast(w0, xt)
                out[t, base] = v
                slow += v != v
            if 0 <= base + 1 < width:
                v = _normal_fast(w1, xt)
                out[t, base + 1] = v
                slow += v != v
            if 0 <= base + 2 < width:
                v = _normal_fast(w2, xt)
                out[t, base + 2] = v
                slow += v != v
            if 0 <= base + 3 < width:
                v = _normal_fast(w3, xt)
                out[t, base + 3] = v
                slow += v != v
    if slow == 0:
        return
    for t in range(count):
        k = np.uint64(index0 + t)
        for c in range(width):
            if out[t, c] != out[t, c]:
                s = np.uint64(s_lo + c)
                w = _word(k, s >> _TWO, d, _ZERO, k0, k1, int(s & _THREE))
                out[t, c] = _normal_slow(w, k, s, d, k0, k1, xt, ft)


def _as_u64(value, name) -> np.uint64:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not 0 <= int(value) < 2**64:
        raise ValueError(f"{name} must be an integer in 0 .. 2**64 - 1, got {value!r}")
    return np.uint64(int(value))


def philox4x64(counter, key) -> tuple:
    """The four 64-bit output words of Philox4x64-10 for one counter and key.

    Parameters
    ----------
    counter : sequence of 4 int
        Counter words ``c0 .. c3`` (each ``0 <= c < 2**64``).
    key : sequence of 2 int
        Key words ``k0, k1``.

    Returns
    -------
    tuple of 4 int
    """
    if len(counter) != 4 or len(key) != 2:
        raise ValueError(f"counter must have 4 words and key 2, got {len(counter)} and {len(key)}")
    c = [_as_u64(v, "counter word") for v in counter]
    k = [_as_u64(v, "key word") for v in key]
    with np.errstate(over="ignore"):
        return tuple(int(v) for v in _philox(c[0], c[1], c[2], c[3], k[0], k[1]))


def seed_key(seed) -> tuple:
    """Philox key ``(seed, KEY_TAG)`` of an integer seed (``0 <= seed < 2**64``)."""
    return int(_as_u64(seed, "seed")), KEY_TAG


def normals(seed, domain: int, index0: int, count: int, streams) -> np.ndarray:
    """Standard normal deviates of streams at consecutive indices.

    Parameters
    ----------
    seed : int
        Generator seed, ``0 <= seed < 2**64``.
    domain : int
        :data:`SAMPLE` or :data:`POWER_ON`.
    index0 : int
        First index (sample number since power-on), ``>= 0``.
    count : int
        Number of indices, ``>= 0``.
    streams : sequence of int
        Stream numbers, strictly increasing, each ``>= 0``.

    Returns
    -------
    numpy.ndarray, shape (count, len(streams))
        ``out[t, j]`` is the deviate of stream ``streams[j]`` at index ``index0 + t``.
    """
    k0, k1 = (np.uint64(v) for v in seed_key(seed))
    if domain not in (SAMPLE, POWER_ON):
        raise ValueError(f"domain must be SAMPLE (0) or POWER_ON (1), got {domain!r}")
    if isinstance(index0, bool) or not isinstance(index0, numbers.Integral) or index0 < 0:
        raise ValueError(f"index0 must be an integer >= 0, got {index0!r}")
    if isinstance(count, bool) or not isinstance(count, numbers.Integral) or count < 0:
        raise ValueError(f"count must be an integer >= 0, got {count!r}")
    st = np.asarray(streams, dtype=np.int64).reshape(-1)
    if st.size and (st.min() < 0 or np.any(np.diff(st) <= 0)):
        raise ValueError(f"streams must be strictly increasing integers >= 0, got {st.tolist()}")
    if st.size == 0:
        return np.empty((int(count), 0))
    s_lo, s_hi = int(st[0]), int(st[-1]) + 1
    block = np.empty((int(count), s_hi - s_lo))
    with np.errstate(over="ignore"):
        _normals_kernel(k0, k1, int(domain), int(index0), int(count), s_lo, s_hi, ZIGGURAT_X, ZIGGURAT_F, block)
    if st.size == s_hi - s_lo:
        return block
    return np.ascontiguousarray(block[:, st - s_lo])


class CounterRng:
    """The counter-based generator of one seed (immutable; no state to advance).

    Parameters
    ----------
    seed : int
        ``0 <= seed < 2**64``.

    Examples
    --------
    >>> rng = CounterRng(7)
    >>> a = rng.normals(SAMPLE, 0, 10, [0, 3])
    >>> b = rng.normals(SAMPLE, 5, 5, [3])
    >>> bool((a[5:, 1] == b[:, 0]).all())
    True
    """

    __slots__ = ("seed",)

    def __init__(self, seed):
        self.seed = int(_as_u64(seed, "seed"))

    def normals(self, domain: int, index0: int, count: int, streams) -> np.ndarray:
        """See :func:`normals`."""
        return normals(self.seed, domain, index0, count, streams)

    def __repr__(self) -> str:
        return f"CounterRng(seed={self.seed})"

    def __eq__(self, other) -> bool:
        return isinstance(other, CounterRng) and other.seed == self.seed

    def __hash__(self) -> int:
        return hash(("CounterRng", self.seed))
