"""Table schedules (model/table.py): the angle and rate of each kind, closed form; validation messages."""

import math

import numpy as np
import pytest

from fogcompass.model.table import MAX_USER_POINTS, TableKind, TableSchedule

DEG = math.radians


def _positions(n, dwell=20.0, slew_deg_s=10.0):
    return TableSchedule(TableKind.POSITIONS, positions=n, dwell_s=dwell, slew_rate=DEG(slew_deg_s))


def test_static_is_zero_and_does_not_turn():
    s = TableSchedule()
    t = np.linspace(-5.0, 500.0, 101)
    assert s.kind is TableKind.STATIC and not s.turns
    assert np.array_equal(s.angle(t), np.zeros_like(t)) and np.array_equal(s.rate_at(t), np.zeros_like(t))
    assert s.angle(3.0).shape == ()


@pytest.mark.parametrize("n,expected_deg", [(2, (0, 180, 360, 540)), (4, (0, 90, 180, 270, 360, 450))])
def test_positions_hold_each_angle_through_its_dwell(n, expected_deg):
    """Position k is held over [k P, k P + dwell] (P = dwell + slew), at k x 360/N deg, going on past 360."""
    s = _positions(n)
    period = s.dwell_s + s.slew_time_s
    for k, want in enumerate(expected_deg):
        t = k * period + np.linspace(0.0, s.dwell_s, 21)
        assert np.degrees(s.angle(t)) == pytest.approx(np.full(21, float(want)), abs=1e-12)
        assert s.rate_at(t) == pytest.approx(np.zeros(21), abs=1e-12)  # k P itself ends a slew: 1e-16 rad/s
    assert s.turns and s.step == pytest.approx(DEG(360.0 / n))


@pytest.mark.parametrize("n", [2, 4, 7])
def test_slew_lasts_pi_over_2_step_over_rate_with_the_peak_rate_halfway(n):
    s = _positions(n, dwell=15.0, slew_deg_s=12.0)
    step = DEG(360.0 / n)
    assert s.slew_time_s == pytest.approx(math.pi / 2.0 * step / DEG(12.0), rel=1e-15)
    t_mid = s.dwell_s + s.slew_time_s / 2.0
    assert float(s.rate_at(t_mid)) == pytest.approx(DEG(12.0), rel=1e-12)
    assert float(s.angle(t_mid)) == pytest.approx(step / 2.0, rel=1e-12)
    # moving strictly inside the slew, at rest at both ends
    inside = s.dwell_s + s.slew_time_s * np.array([1e-6, 0.5, 1.0 - 1e-6])
    assert np.all(s.rate_at(inside) > 0)
    assert float(s.angle(s.dwell_s + s.slew_time_s)) == pytest.approx(step, rel=1e-12)
    assert float(s.rate_at(s.dwell_s + s.slew_time_s)) == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("schedule", [
    _positions(4),
    _positions(2, dwell=7.0, slew_deg_s=25.0),
    TableSchedule(TableKind.CONTINUOUS, rate=DEG(-6.0)),
    TableSchedule(TableKind.USER, points=((0.0, 0.0), (10.0, DEG(90.0)), (25.0, DEG(-30.0)), (40.0, DEG(-30.0)))),
], ids=["4-position", "2-position", "continuous", "user"])
def test_rate_is_the_derivative_of_the_angle_and_the_angle_is_continuous(schedule):
    """Central differences of angle() at 1 us reproduce rate_at() to 1e-6 rad/s (at a slew's ends the
    acceleration jumps: the difference is off by |accel| h / 4 < 1e-7 there); no jump larger than max rate x
    grid step anywhere."""
    t = np.linspace(-3.0, 200.0, 203_001)
    h = 1e-6
    numeric = (schedule.angle(t + h) - schedule.angle(t - h)) / (2 * h)
    assert np.max(np.abs(numeric - schedule.rate_at(t))) < 1e-6
    rate_max = np.max(np.abs(schedule.rate_at(t)))
    assert np.max(np.abs(np.diff(schedule.angle(t)))) <= rate_max * (t[1] - t[0]) * (1 + 1e-9)


def test_continuous_is_rate_times_t():
    s = TableSchedule(TableKind.CONTINUOUS, rate=DEG(6.0))
    t = np.array([-1.0, 0.0, 10.0, 60.0, 1e4])
    assert np.array_equal(s.angle(t), DEG(6.0) * t)
    assert np.array_equal(s.rate_at(t), np.full(5, DEG(6.0)))
    assert float(s.angle(60.0)) == pytest.approx(2 * math.pi, rel=1e-15)  # unwrapped, one turn a minute


def test_user_points_blend_with_a_cosine_and_hold_outside():
    pts = ((5.0, DEG(10.0)), (15.0, DEG(50.0)), (20.0, DEG(50.0)), (30.0, DEG(-20.0)))
    s = TableSchedule(TableKind.USER, points=pts)
    # holds before the first and after the last point
    assert np.degrees(s.angle([-100.0, 0.0, 5.0])) == pytest.approx([10.0, 10.0, 10.0], abs=1e-12)
    assert np.degrees(s.angle([30.0, 31.0, 1e6])) == pytest.approx([-20.0] * 3, abs=1e-12)
    assert np.array_equal(s.rate_at([0.0, 5.0, 30.0, 100.0]), np.zeros(4))
    # the cosine blend: a0 + (a1 - a0) (1 - cos(pi u)) / 2, u the fraction of the interval
    for u in (0.1, 0.25, 0.5, 0.9):
        t = 5.0 + 10.0 * u
        assert math.degrees(float(s.angle(t))) == pytest.approx(10.0 + 40.0 * 0.5 * (1 - math.cos(math.pi * u)))
        assert float(s.rate_at(t)) == pytest.approx(DEG(40.0) * 0.5 * math.pi * math.sin(math.pi * u) / 10.0)
    # equal neighbours hold; every point is reached with zero rate
    assert np.degrees(s.angle([15.0, 17.5, 20.0])) == pytest.approx([50.0] * 3, abs=1e-12)
    assert np.array_equal(s.rate_at([15.0, 17.5, 20.0]), np.zeros(3))
    assert s.turns
    single = TableSchedule("user", points=[(3.0, 1.25)])
    assert np.array_equal(single.angle([0.0, 3.0, 9.0]), np.full(3, 1.25)) and not single.turns
    assert not TableSchedule("user", points=[(0.0, 1.0), (5.0, 1.0)]).turns
    assert s.points == tuple((float(a), float(b)) for a, b in pts)  # stored as plain floats


def test_user_points_take_an_array():
    arr = np.array([[0.0, 0.0], [10.0, 1.0]])
    s = TableSchedule("user", points=arr)
    assert s.points == ((0.0, 0.0), (10.0, 1.0)) and hash(s) == hash(TableSchedule("user", points=arr))


@pytest.mark.parametrize("kwargs,pattern", [
    ({"kind": "spin"}, r"kind must be one of static, positions, continuous, user, got 'spin'"),
    ({"kind": "positions", "positions": 1}, r"positions must be an integer 2\.\.360, got 1"),
    ({"kind": "positions", "positions": 361}, r"positions must be an integer 2\.\.360, got 361"),
    ({"kind": "positions", "positions": 4.0}, r"positions must be an integer 2\.\.360, got 4\.0"),
    ({"kind": "positions", "positions": True}, r"positions must be an integer 2\.\.360, got True"),
    ({"kind": "positions", "dwell_s": 0.0}, r"dwell_s must be > 0, got 0\.0"),
    ({"kind": "positions", "dwell_s": math.nan}, r"dwell_s must be a finite number, got nan"),
    ({"kind": "positions", "slew_rate": -1.0}, r"slew_rate must be > 0, got -1\.0"),
    ({"kind": "positions", "slew_rate": "fast"}, r"slew_rate must be a finite number, got 'fast'"),
    ({"kind": "continuous", "rate": 0.0}, r"rate must be non-zero for a continuous rotation \(use kind='static'\)"),
    ({"kind": "continuous", "rate": math.inf}, r"rate must be a finite number, got inf"),
    ({"kind": "user", "points": ()}, r"points must be 1\.\.100000 \(time \[s\], angle \[rad\]\) pairs, got shape \(0, 2\)"),
    ({"kind": "user", "points": ((0.0, 1.0, 2.0),)}, r"pairs, got shape \(1, 3\)"),
    ({"kind": "user", "points": ((0.0, math.nan),)}, r"points must be finite"),
    ({"kind": "user", "points": ((0.0, 0.0), (5.0, 1.0), (5.0, 2.0))},
     r"point times must increase strictly, got 5 s then 5 s"),
    ({"kind": "user", "points": ((3.0, 0.0), (1.0, 1.0))}, r"point times must increase strictly, got 3 s then 1 s"),
])
def test_bad_schedules_are_refused_naming_the_parameter(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        TableSchedule(**kwargs)


def test_too_many_user_points_are_refused():
    pts = np.stack([np.arange(MAX_USER_POINTS + 1.0), np.zeros(MAX_USER_POINTS + 1)], axis=1)
    pattern = rf"points must be 1\.\.{MAX_USER_POINTS} .* got shape \({MAX_USER_POINTS + 1}, 2\)"
    with pytest.raises(ValueError, match=pattern):
        TableSchedule("user", points=pts)


def test_settings_of_other_kinds_are_not_checked():
    """positions/dwell/rate only matter for their own kind: a static table with positions=1 is fine."""
    assert TableSchedule("static", positions=1, rate=0.0).kind is TableKind.STATIC
    assert TableSchedule("continuous", rate=0.1, dwell_s=-1.0).kind is TableKind.CONTINUOUS


def test_describe_names_the_kind_with_units():
    assert TableSchedule().describe() == "static table (one position)"
    assert TableSchedule("continuous", rate=DEG(6.0)).describe() == "continuous rotation at 6 deg/s"
    assert _positions(4, dwell=30.0).describe() == (
        "4-position indexing, 30 s dwell, slews at 10 deg/s peak (14.1 s each)")
    assert TableSchedule("user", points=((2.0, 0.0), (12.5, 1.0), (40.0, 2.0))).describe() == (
        "user schedule of 3 points over 38 s")
