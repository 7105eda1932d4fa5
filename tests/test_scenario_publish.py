"""Scenario runs are published as one folder (issue 23, item 8): a run replaces only a run of the same scenario and
whole, never mixing two runs; a folder of another scenario's run, of several runs or of the user's files is refused
before the run starts; a failed or killed run leaves the previous run whole.  The scenario here is a stand-in module
(the publishing is what is tested; every real scenario goes through the same ``run_scenario``)."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import types

import pytest

from fogcompass import atomic
from fogcompass.scenarios import runner
from fogcompass.scenarios.runner import RUN_MANIFEST, run_scenario

FAKE = '''
import time
from pathlib import Path
from fogcompass.scenarios.runner import ScenarioResult
NAME = TITLE = DESCRIPTION = "{name}"
def run(ctx):
    (Path(ctx.out_dir) / "{name}_only.txt").write_text("{name}", encoding="utf-8")
    (Path(ctx.out_dir) / "shared.txt").write_text("{name} seed %d" % ctx.seed, encoding="utf-8")
    if ctx.seed == 99:
        raise RuntimeError("the scenario failed")
    if ctx.seed == 98:
        print("written", flush=True)
        time.sleep(60)
    return ScenarioResult(results={{"seed": ctx.seed}})
'''


def _install(monkeypatch, *names):
    for name in names:
        mod = types.ModuleType(f"fogcompass.scenarios.{name}")
        exec(FAKE.format(name=name), mod.__dict__)
        monkeypatch.setitem(sys.modules, f"fogcompass.scenarios.{name}", mod)
    monkeypatch.setattr(runner, "SCENARIO_NAMES", runner.SCENARIO_NAMES + names)


def _files(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


@pytest.mark.parametrize("swap", [True, False], ids=["exchange", "rename-aside"])
def test_a_second_run_replaces_the_first_whole(monkeypatch, tmp_path, swap):
    _install(monkeypatch, "fake_a")
    if not swap:
        monkeypatch.setattr(atomic, "_exchange", lambda a, b: False)
    out = tmp_path / "runs" / "fake_a"
    run_scenario("fake_a", out, seed=1)
    first = _files(out)
    assert RUN_MANIFEST in first and "results.json" in first and "report.md" in first
    manifest = json.loads((out / RUN_MANIFEST).read_text())
    assert manifest["scenario"] == "fake_a" and set(manifest["files"]) == set(first) - {RUN_MANIFEST}
    (out / "fake_a_only.txt").unlink()  # the second run writes it again; a leftover of run 1 would show as a mix
    run_scenario("fake_a", out, seed=2)
    assert _files(out) == first
    assert (out / "shared.txt").read_text() == "fake_a seed 2"
    assert json.loads((out / "results.json").read_text())["meta"]["seed"] == 2
    assert sorted(p.name for p in out.parent.iterdir()) == ["fake_a"]  # no staging or old folder left (and no FMU
    # cache: this scenario builds none)
    assert (os.stat(out).st_mode & 0o777) == 0o777 & ~_umask()


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def test_a_run_into_another_scenarios_folder_is_refused_and_changes_nothing(monkeypatch, tmp_path):
    _install(monkeypatch, "fake_a", "fake_b")
    out = tmp_path / "out"
    run_scenario("fake_a", out, seed=1)
    before = {f: (out / f).read_bytes() for f in _files(out)}
    with pytest.raises(ValueError, match=r"holds a run of scenario 'fake_a', not 'fake_b'"):
        run_scenario("fake_b", out, seed=1)
    assert {f: (out / f).read_bytes() for f in _files(out)} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_the_parent_of_several_runs_and_a_folder_of_user_files_are_refused(monkeypatch, tmp_path):
    _install(monkeypatch, "fake_a", "fake_b")
    parent = tmp_path / "scenarios"
    run_scenario("fake_a", parent / "fake_a")
    with pytest.raises(ValueError, match=r"holds runs of other scenarios \(fake_a\)"):
        run_scenario("fake_b", parent)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep", encoding="utf-8")
    with pytest.raises(ValueError, match=r"holds files that are not a scenario run \(notes.txt\)"):
        run_scenario("fake_a", mine)
    assert (mine / "notes.txt").read_text() == "keep"
    run_scenario("fake_a", parent / "fake_a")
    (parent / "fake_a" / "notes.txt").write_text("added by hand", encoding="utf-8")
    with pytest.raises(ValueError, match=r"holds 'notes.txt', which is not a file of its fake_a run"):
        run_scenario("fake_a", parent / "fake_a")
    (parent / "fake_a" / "notes.txt").unlink()
    (parent / "fake_a" / RUN_MANIFEST).write_text("{", encoding="utf-8")
    with pytest.raises(ValueError, match=r"is damaged"):
        run_scenario("fake_a", parent / "fake_a")


def test_a_run_folder_of_an_earlier_version_of_the_same_scenario_is_replaced(monkeypatch, tmp_path):
    _install(monkeypatch, "fake_a")
    out = tmp_path / "fake_a"
    (out / "fmu").mkdir(parents=True)
    (out / "fmu" / "FogImu.fmu").write_bytes(b"PK")
    (out / "results.json").write_text(json.dumps({"meta": {"scenario": "fake_a"}}), encoding="utf-8")
    (out / "report.md").write_text("old", encoding="utf-8")
    (out / "old_table.csv").write_text("x\n1\n", encoding="utf-8")
    run_scenario("fake_a", out)
    files = _files(out)
    assert "old_table.csv" not in files and "fmu/FogImu.fmu" not in files  # the FMU cache is beside it now
    assert (out / "report.md").read_text() != "old"


def test_a_failed_run_leaves_the_previous_run_whole(monkeypatch, tmp_path):
    _install(monkeypatch, "fake_a")
    out = tmp_path / "fake_a"
    run_scenario("fake_a", out, seed=1)
    before = {f: (out / f).read_bytes() for f in _files(out)}
    with pytest.raises(RuntimeError, match="the scenario failed"):
        run_scenario("fake_a", out, seed=99)
    assert {f: (out / f).read_bytes() for f in _files(out)} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fake_a"]


def test_a_killed_run_leaves_the_previous_run_whole(tmp_path):
    out = tmp_path / "fake_a"
    code = textwrap.dedent(f'''
        import sys, types
        from fogcompass.scenarios import runner
        mod = types.ModuleType("fogcompass.scenarios.fake_a")
        exec({FAKE.format(name="fake_a")!r}, mod.__dict__)
        sys.modules["fogcompass.scenarios.fake_a"] = mod
        runner.SCENARIO_NAMES += ("fake_a",)
        runner.run_scenario("fake_a", {str(out)!r}, seed=int(sys.argv[1]))
    ''')
    subprocess.run([sys.executable, "-c", code, "1"], check=True, timeout=120)
    before = {f: (out / f).read_bytes() for f in _files(out)}
    proc = subprocess.Popen([sys.executable, "-c", code, "98"], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "written"  # the new run's files are in its staging folder
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        proc.kill()
    assert {f: (out / f).read_bytes() for f in _files(out)} == before
    left = [p.name for p in tmp_path.iterdir() if p.name != "fake_a"]
    assert len(left) == 1 and left[0].startswith(".fake_a.") and left[0].endswith(".part")  # hidden, beside it


def test_the_cli_refuses_a_folder_of_another_scenario_before_running(tmp_path):
    out = tmp_path / "sc"
    out.mkdir()
    (out / RUN_MANIFEST).write_text(json.dumps({"scenario": "rapid_startup", "files": []}), encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "fogcompass", "scenario", "run", "noise_table", "--quick", "-o",
                           str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "holds a run of scenario 'rapid_startup', not 'noise_table'" in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == [RUN_MANIFEST]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sc"]  # refused before the run: no staging folder made
