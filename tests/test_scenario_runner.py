"""Scenario runner: deterministic parallel map (processes and dask), files, errors."""

import json

import numpy as np
import pytest

from fogcompass.scenarios.runner import SCENARIO_NAMES, Context, Progress, _jsonable, list_scenarios, run_scenario


def _task(args):
    """A seeded random task (top level: picklable for processes and dask)."""
    seed_seq, n = args
    rng = np.random.default_rng(seed_seq)
    return float(rng.standard_normal(n).sum())


def _tasks(ctx):
    return [(ctx.task_seed(i), 1000) for i in range(12)]


@pytest.mark.slow
def test_map_is_deterministic_over_workers_and_dask(tmp_path):
    from dask.distributed import LocalCluster

    one = Context(out_dir=tmp_path, workers=1, seed=3)
    two = Context(out_dir=tmp_path, workers=2, seed=3)
    a = one.map(_task, _tasks(one))
    b = two.map(_task, _tasks(two))
    assert a == b
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        d = Context(out_dir=tmp_path, dask_address=cluster.scheduler_address, seed=3)
        c = d.map(_task, _tasks(d))
    assert c == a
    other = Context(out_dir=tmp_path, seed=4)
    assert other.map(_task, _tasks(other)) != a


def test_progress_bar_reaches_the_total(capsys):
    import sys

    p = Progress("runs", 3, stream=sys.stderr)
    for _ in range(3):
        p.update()
    err = capsys.readouterr().err
    assert "runs [" in err and "3/3" in err


def test_every_scenario_is_listed_with_title_and_description():
    items = list_scenarios()
    assert [n for n, _, _ in items] == list(SCENARIO_NAMES)
    assert all(t and d for _, t, d in items)


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="scenario must be one of .*got 'nope'"):
        run_scenario("nope", tmp_path)
    with pytest.raises(ValueError, match="seeds must be an integer >= 1"):
        run_scenario("rapid_startup", tmp_path, seeds=0)
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        run_scenario("rapid_startup", tmp_path, workers=0)


def test_jsonable_handles_numpy_and_non_finite():
    out = _jsonable({"a": np.arange(3), "b": np.float64("nan"), "c": (np.int64(2), np.bool_(True))})
    assert json.loads(json.dumps(out)) == {"a": [0, 1, 2], "b": None, "c": [2, True]}


def test_every_estimator_has_a_plot_colour_in_registry_order():
    from fogcompass.model import estimators
    from fogcompass.scenarios._plotting import METHOD_COLORS, method_color

    assert list(METHOD_COLORS) == list(estimators.names())
    assert len(set(METHOD_COLORS.values())) == len(METHOD_COLORS)
    assert method_color("okf_settled") == METHOD_COLORS["okf"] and method_color("other") == "C7"


_CALLS = []


def _impure_task(x):
    """A task whose result depends on what ran before it in the same process (a hidden counter)."""
    _CALLS.append(x)
    return {"x": x, "value": np.full(2, float(len(_CALLS)))}


def test_rerun_alone_finds_a_task_that_depends_on_its_process(tmp_path):
    """The scenario tests' worker-count check (tests/scenario_maps.py) records every Context.map call and re-runs
    tasks alone: a pure task passes, one that depends on the tasks run before it in its process is reported."""
    from scenario_maps import recorded_maps, rerun_alone, same

    ctx = Context(out_dir=tmp_path, workers=1, seed=3)
    with recorded_maps() as maps:
        ctx.map(_task, _tasks(ctx), label="pure")
    assert [label for label, *_ in maps] == ["pure"] and rerun_alone(maps) == []
    _CALLS.clear()
    with recorded_maps() as maps:
        ctx.map(_impure_task, [1, 2, 3], label="impure")
    assert rerun_alone(maps) == [("impure", 2), ("impure", 0)]
    assert same({"a": [1.0, np.array([np.nan])]}, {"a": [1.0, np.array([np.nan])]})
    assert not same((1.0,), [1.0]) and not same(np.zeros(2), np.zeros(3)) and not same({"a": 1}, {"b": 1})
