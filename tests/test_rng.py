"""The counter-based generator: Philox4x64-10 against numpy's, the ziggurat, the layout."""

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from scipy import stats

from fogcompass.model import rng
from fogcompass.model.rng import POWER_ON, SAMPLE, ZIGGURAT_F, ZIGGURAT_R, ZIGGURAT_V, ZIGGURAT_X, CounterRng


@pytest.mark.parametrize("key", [(0, 0), (5, 7), (2**64 - 1, rng.KEY_TAG), (123456789, 987654321)])
def test_philox_words_equal_numpys_philox_bit_generator(key):
    """Reference: numpy.random.Philox (Philox4x64-10 of Salmon et al. 2011), which increments its
    counter before each block: its first four raw words are our block at counter (c + 1)."""
    for c0 in (0, 1, 2**40, 2**64 - 2):
        bg = np.random.Philox(key=np.array(key, dtype=np.uint64), counter=np.array([c0, 3, 0, 9], dtype=np.uint64))
        expected = tuple(int(v) for v in bg.random_raw(4))
        assert rng.philox4x64((c0 + 1, 3, 0, 9), key) == expected


def test_philox_rejects_out_of_range_words():
    with pytest.raises(ValueError, match=r"counter word must be an integer in 0 .. 2\*\*64 - 1, got -1"):
        rng.philox4x64((-1, 0, 0, 0), (0, 0))
    with pytest.raises(ValueError, match="counter must have 4 words and key 2"):
        rng.philox4x64((0, 0, 0), (0, 0))


def test_ziggurat_tables_close_and_every_layer_has_area_v():
    x, f = ZIGGURAT_X, ZIGGURAT_F
    assert x[1] == ZIGGURAT_R and x[256] == 0.0 and f[256] == 1.0
    assert np.all(np.diff(x) < 0)
    widths = x[1:256] * (f[2:257] - f[1:256])  # layers 1..255: x_i (f_{i+1} - f_i)
    assert np.allclose(widths[:-1], ZIGGURAT_V, rtol=1e-12, atol=0)
    # the top layer closes the recurrence at x = 0 (residual of the bisected r)
    assert widths[-1] == pytest.approx(ZIGGURAT_V, rel=1e-9)
    base = x[0] * math.exp(-0.5 * ZIGGURAT_R**2)
    assert base == pytest.approx(ZIGGURAT_V, rel=1e-15)
    tail = math.sqrt(math.pi / 2) * math.erfc(ZIGGURAT_R / math.sqrt(2))
    assert ZIGGURAT_R * math.exp(-0.5 * ZIGGURAT_R**2) + tail == pytest.approx(ZIGGURAT_V, rel=1e-14)


def test_a_deviate_depends_only_on_seed_domain_index_and_stream():
    g = CounterRng(42)
    whole = g.normals(SAMPLE, 0, 400, np.arange(20))
    parts = np.vstack([g.normals(SAMPLE, 0, 7, np.arange(20)), g.normals(SAMPLE, 7, 393, np.arange(20))])
    assert np.array_equal(whole, parts)
    subset = g.normals(SAMPLE, 100, 50, [2, 9, 17])
    assert np.array_equal(subset, whole[100:150][:, [2, 9, 17]])
    assert not np.array_equal(g.normals(POWER_ON, 0, 400, np.arange(20)), whole)
    assert not np.array_equal(CounterRng(43).normals(SAMPLE, 0, 400, np.arange(20)), whole)
    assert CounterRng(42) == g and hash(CounterRng(42)) == hash(g)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_deviates_are_standard_normal(seed):
    """1.2 M deviates per seed: moments, KS distance, the tail mass beyond r, independence of neighbours."""
    z = CounterRng(seed).normals(SAMPLE, 0, 100_000, np.arange(12))
    flat = z.ravel()
    n = flat.size
    assert abs(flat.mean()) < 4.0 / math.sqrt(n)
    assert abs(flat.var() - 1.0) < 4.0 * math.sqrt(2.0 / n)
    assert abs(stats.skew(flat)) < 4.0 * math.sqrt(6.0 / n)
    assert abs(stats.kurtosis(flat)) < 4.0 * math.sqrt(24.0 / n)
    assert stats.kstest(flat, "norm").pvalue > 1e-3
    p_tail = math.erfc(ZIGGURAT_R / math.sqrt(2.0))
    k = int(np.sum(np.abs(flat) > ZIGGURAT_R))
    assert abs(k - n * p_tail) < 5.0 * math.sqrt(n * p_tail)
    for lag_pair in ((flat[:-1], flat[1:]), (z[:-1].ravel(), z[1:].ravel())):
        r = np.corrcoef(*lag_pair)[0, 1]
        assert abs(r) < 4.0 / math.sqrt(n)


def test_plain_python_kernel_gives_the_same_numbers_as_the_compiled_one(tmp_path):
    """Without numba (a child process where ``import numba`` fails) the same functions run as plain
    Python on numpy uint64 scalars and give the same deviates bit for bit -- rare paths included: the
    block is chosen to contain tail draws, and all of it is far more than the ~1.5 % wedge draws."""
    if not rng.HAVE_NUMBA:
        pytest.skip("numba is not installed here: this process already runs the plain-Python kernel")
    ref = CounterRng(9).normals(SAMPLE, 0, 3000, np.arange(8))
    tail_rows = np.flatnonzero(np.any(np.abs(ref) > ZIGGURAT_R, axis=1))
    assert tail_rows.size > 0
    lo = max(0, int(tail_rows[0]) - 20)
    out = tmp_path / "plain.npy"
    code = textwrap.dedent(f"""
        import sys
        sys.modules["numba"] = None
        import numpy as np
        from fogcompass.model import rng
        assert not rng.HAVE_NUMBA
        np.save({str(out)!r}, rng.CounterRng(9).normals(rng.SAMPLE, {lo}, 40, np.arange(8)))
    """)
    subprocess.run([sys.executable, "-c", code], check=True, timeout=600)
    assert np.array_equal(np.load(out), ref[lo:lo + 40])


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match=r"seed must be an integer in 0 .. 2\*\*64 - 1, got -3"):
        CounterRng(-3)
    with pytest.raises(ValueError, match="domain must be SAMPLE"):
        rng.normals(1, 5, 0, 1, [0])
    with pytest.raises(ValueError, match="streams must be strictly increasing"):
        rng.normals(1, SAMPLE, 0, 1, [3, 3])
    with pytest.raises(ValueError, match="index0 must be an integer >= 0, got -1"):
        rng.normals(1, SAMPLE, -1, 1, [0])
