"""Skip a test whose tool is missing here -- or fail, when the run says the tool must be there."""

import os

import pytest


def require_tool(tool: str, available: bool, reason: str) -> None:
    """Skip the test when ``tool`` is missing here, printing ``reason`` -- unless the run requires the tool.

    ``$FOGCOMPASS_REQUIRE_TOOLS`` (comma-separated; ``.ci/run`` sets it to every tool it installs)
    turns the skip into a failure, so a test CI should run cannot skip there unseen.
    """
    if available:
        return
    required = {t.strip() for t in os.environ.get("FOGCOMPASS_REQUIRE_TOOLS", "").split(",") if t.strip()}
    if tool in required:
        pytest.fail(f"{tool} is required in this run (FOGCOMPASS_REQUIRE_TOOLS) but missing: {reason}")
    print(f"SKIP ({tool} missing): {reason}")
    pytest.skip(f"{tool} missing: {reason}")


def compliance_checker():
    """The FMI Compliance Checker (``fmuCheck.linux64``) if this machine has one, else None.

    It is built from its public sources (see shared/tools/fmi-checkers.md), which no package registry
    carries, so CI machines do not have it; set FMUCHECK to its path, or build it under
    ~/.cache/fmi-tools/install/.
    """
    from pathlib import Path

    checker = os.environ.get("FMUCHECK") or str(Path.home() / ".cache" / "fmi-tools" / "install" / "fmuCheck.linux64")
    return checker if Path(checker).is_file() else None


def assert_compliant(checker, fmu, tmp_path) -> None:
    """Run the checker on ``fmu`` (0.01 s step, 10 s): exit 0 and not one warning or error."""
    import subprocess

    name = fmu.stem
    log = tmp_path / f"{name}.log"
    proc = subprocess.run([checker, "-h", "0.01", "-s", "10", "-o", str(tmp_path / f"{name}.csv"), "-e", str(log),
                           str(fmu)], capture_output=True, text=True, timeout=300)
    text = log.read_text(errors="replace")
    assert proc.returncode == 0, text[-2000:]
    bad = [ln for ln in text.splitlines() if "[WARNING]" in ln or "[ERROR]" in ln or "[FATAL]" in ln]
    assert bad == [], bad
    assert "0 Warning(s)" in text and "0 Error(s)" in text


def marks_users(*marks):
    """Decorate a fixture function (below ``@pytest.fixture``) so that every test using it gets ``marks``.

    E.g. a module fixture that runs a scenario for a minute: ``@marks_users("slow", "fmu")``; the marks are
    applied at collection by ``tests/conftest.py`` (``pytest_collection_modifyitems``), so ``-m "not slow"``
    deselects every test that would set the fixture up.
    """
    def decorate(func):
        func.test_marks = tuple(marks)
        return func

    return decorate
