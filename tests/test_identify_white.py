"""identify_white: the white-noise level and MA(1) theta that `fogcompass filter` sets its filters up from.

The reference numbers are those of the function it replaces, ``fogcompass.cli._identify_white`` at commit
ea307a1 (before the CLI was split into fogcompass.commands), for the same seeded series: the result must be
identical to the last bit there.  Here they are compared to 1e-12 (relative): the variance and ACF(1) are
``numpy.dot`` sums, and OpenBLAS (``DYNAMIC_ARCH``) picks its dot kernel, and with it the order of the
additions, by the CPU it runs on, so the last bits of theta differ from one processor to another (measured:
0.30140481099565064 against 0.3014048109956503 on an AMD EPYC with AVX-512, 1.1e-15 relative).
"""

import math

import numpy as np
import pytest

from fogcompass.model.identify import WhiteLevel, identify_white, ma1_theta_from_r1


def _pair(white: WhiteLevel) -> tuple:
    return white.arw, white.ma1_theta


def test_identify_white_gives_the_old_numbers():
    e = np.random.default_rng(7).standard_normal(10001) * 1e-5
    ma1 = e[1:] + 0.3 * e[:-1] + 7e-5  # MA(1), theta 0.3, rad/s at 100 Hz
    assert _pair(identify_white(ma1, 100.0)) == pytest.approx((1.2935986275548205e-06, 0.3014048109956503), rel=1e-12)
    walk = np.cumsum(np.random.default_rng(8).standard_normal(5000))  # ACF(1) ~ 1: clipped to 0.49
    assert _pair(identify_white(walk, 10.0)) == pytest.approx((10.983065208011375, 0.8173495026313018), rel=1e-12)
    assert identify_white(walk, 10.0).ma1_theta == ma1_theta_from_r1(0.49)
    diff = np.diff(np.random.default_rng(9).standard_normal(5001))  # ACF(1) ~ -1/2: clipped to -0.49
    assert _pair(identify_white(diff, 1.0)) == pytest.approx((0.20240304256603275, -0.8173495026313018), rel=1e-12)


def test_identify_white_of_a_constant_is_zero():
    assert identify_white(np.full(50, 3.0), 100.0) == WhiteLevel(0.0, 0.0)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_identify_white_recovers_the_arw_of_white_noise(seed):
    """White rate noise of ARW N = 0.01 deg/sqrt(h) at 100 Hz (sigma = N sqrt(fs)), 1e5 samples: theta is 0
    within 4 standard errors (1/sqrt(n) = 0.32 %), N within 1.5 % (its standard error, about 0.35 %, comes
    mostly from the factor 1 + theta)."""
    fs, arw = 100.0, math.radians(0.01) / 60.0
    x = np.random.default_rng(seed).standard_normal(100_000) * arw * math.sqrt(fs)
    white = identify_white(x, fs)
    assert white.arw == pytest.approx(arw, rel=0.015)
    assert abs(white.ma1_theta) < 4 / math.sqrt(x.size)
