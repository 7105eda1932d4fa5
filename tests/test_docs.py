"""The documentation: the Sphinx build with warnings as errors, its generated FMU tables, the README.

The docs build (``sphinx-build -W --keep-going -n``, nitpicky) runs on a copy of ``docs/`` in
``tmp_path``, offline (the intersphinx inventories are files in ``docs/_inventories``), so a broken
reference, a docstring that is not valid reStructuredText or a missing figure fails the suite.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fogcompass.fmu.contract import CONTRACTS

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"

#: the README's two quick-start commands, as .ci/run runs them
QUICK_START = ('python3 -m venv .venv && .venv/bin/python -m pip install -e ".[dev]" && .venv/bin/fogcompass demo',
               ".venv/bin/python -m pytest")


def _extension():
    """The local Sphinx extension ``docs/_ext/fmu_contract.py`` (not a package: loaded from its file)."""
    spec = importlib.util.spec_from_file_location("fmu_contract", DOCS / "_ext" / "fmu_contract.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sphinx_build(src: Path, out: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-n", "-q", "-b", "html", str(src), str(out)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=1200)


def _copy_docs(dest: Path) -> Path:
    shutil.copytree(DOCS, dest, ignore=shutil.ignore_patterns("_build", "_autosummary", "__pycache__"))
    return dest


def test_fmu_variable_rows_are_the_contract():
    ext = _extension()
    for name, table in CONTRACTS.items():
        rows = ext.variable_rows(name)
        assert [r[0] for r in rows] == [f"``{v.name}``" for v in table], name
        for row, var in zip(rows, table):
            assert row[1] == var.kind and row[2].startswith(var.causality)
            assert (row[4] == f"``{var.unit}``") if var.unit else row[4] == ""
            for choice in var.choices or ():
                assert f"``{choice}``" in row[6], (name, var.name, choice)
    with pytest.raises(ValueError, match="FMU 'Compass' is not in fogcompass.fmu.contract.CONTRACTS"):
        ext.variable_rows("Compass")


def test_fmu_overview_has_every_variable_in_its_causality_column():
    header, rows = _extension().overview_rows()
    assert header == ["FMU", "parameters", "inputs", "outputs"]
    assert [r[0] for r in rows] == [f"``{n}``" for n in CONTRACTS]
    for row, table in zip(rows, CONTRACTS.values()):
        for var in table:
            column = {"parameter": 1, "input": 2, "output": 3}[var.causality]
            assert f"``{var.name}``" in row[column], var.name


def test_the_fmu_page_generates_every_table_and_types_none():
    page = (DOCS / "fmus.md").read_text(encoding="utf-8")
    assert page.count(".. fmu-overview::") == 1
    assert re.findall(r"^\.\. fmu-variables:: (\w+)$", page, flags=re.M) == list(CONTRACTS)
    # no variable table typed by hand: a contract-only name appears only in the generated tables
    assert "sway_yaw_period_s" not in page and "turn_on_bias_sigma_deg_h" not in page


def test_readme_quick_start_is_the_two_commands_ci_runs():
    readme = README.read_text(encoding="utf-8")
    quick = readme[readme.index("## Quick start"):]
    block = quick[quick.index("```bash\n") + len("```bash\n"):quick.index("\n```", quick.index("```bash\n"))]
    assert tuple(block.split("\n")) == QUICK_START
    assert "Python 3.11+ with its `venv` module (Debian/Ubuntu: `apt install python3-venv`)" in readme
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert QUICK_START[0] in ci and QUICK_START[1] in ci


def test_readme_links_into_the_docs_exist():
    readme = README.read_text(encoding="utf-8")
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", readme)
    local = [link for link in links if not re.match(r"\w+://", link)]
    assert {"docs/getting-started.md", "docs/fmus.md", "docs/systems.md", "docs/hardware.md",
            "docs/scenarios.md", "docs/benchmarks.md"} <= set(local)
    missing = [link for link in local if not (ROOT / link).is_file()]
    assert not missing, f"README links to missing files: {missing}"


@pytest.mark.slow
def test_docs_build_with_warnings_as_errors(tmp_path):
    src = _copy_docs(tmp_path / "docs")
    start = time.perf_counter()
    proc = _sphinx_build(src, tmp_path / "html")
    elapsed = time.perf_counter() - start
    assert proc.returncode == 0, f"sphinx-build -W failed ({elapsed:.0f} s):\n{proc.stdout[-4000:]}\n{proc.stderr[-8000:]}"
    print(f"docs build: {elapsed:.1f} s")
    html = (tmp_path / "html" / "fmus.html").read_text(encoding="utf-8")
    for name, table in CONTRACTS.items():
        assert f'id="{name.lower()}"' in html, name
        for var in table:
            assert f'<span class="pre">{var.name}</span>' in html, (name, var.name)
    # the API reference covers the packages, the scenario figures are in the site
    api = tmp_path / "html" / "_autosummary"
    for package in ("fogcompass", "fogcompass.model", "fogcompass.fmu", "fogcompass.hw", "fogcompass.scenarios",
                    "fogcompass.model.kalman", "fogcompass.fmu.contract", "fogcompass.hw.profiles"):
        assert (api / f"{package}.html").is_file(), package
    figures = sorted(p.name for p in (DOCS / "figures").glob("*.png"))
    assert figures
    images = {p.name for p in (tmp_path / "html" / "_images").glob("*.png")}
    assert set(figures) <= images



def test_the_vehicle_page_system_file_runs_with_every_input_connected(nat, tmp_path):
    """docs/vehicle.md's complete system file, with the session's FMUs beside it: no unconnected input; on its
    swaying base method auto takes the swaying method (its model holds, a finite sigma) and claims no alignment
    in the first minute."""
    import re

    from fogcompass.fmu.cosim import SystemSpec, run_system

    text = (DOCS / "vehicle.md").read_text(encoding="utf-8")
    block = re.search(r"## A complete system file.*?```text\n(.*?)```", text, re.S).group(1)
    for name in ("Platform", "FogImu", "Gyrocompass"):
        shutil.copy(nat / f"{name}.fmu", tmp_path / f"{name}.fmu")
    path = tmp_path / "ship.txt"
    path.write_text(block.replace("stop 600", "stop 60"), encoding="utf-8")
    spec = SystemSpec.load(path)
    warnings = []
    res = run_system(spec, warn=warnings.append)
    assert warnings == []
    assert len(spec.connections) == 24
    assert not (res["compass.aligned"] > 0).any()
    assert res["compass.static"][-1] == 1 and res["compass.heading_sigma_deg"][-1] < 10.0
