"""Two builds into one folder at once both succeed and leave whole FMUs (each is made in a private
place and renamed into the folder); a failed build leaves the FMU that was there."""

import subprocess
import sys
import zipfile

import pytest
from fmpy.validation import validate_fmu

from fogcompass.fmu.build import build_fmu

pytestmark = pytest.mark.fmu  # the builds are what is tested: each into its own folder, not the session's


@pytest.mark.parametrize("binary", ["native", "shim"])
def test_two_concurrent_builds_into_one_folder_both_succeed(tmp_path, binary):
    out = tmp_path / "fmu"
    argv = [sys.executable, "-m", "fogcompass", "build-fmus", "-o", str(out), "--binary", binary,
            "--fmu", "Swakf", "--platforms", "host"]
    if binary == "shim":
        argv.remove("--platforms")
        argv.remove("host")
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, results):
        assert p.returncode == 0, err
    fmu = out / "Swakf.fmu"
    with zipfile.ZipFile(fmu) as z:
        assert z.testzip() is None and "modelDescription.xml" in z.namelist()
    assert validate_fmu(str(fmu)) == []
    assert sorted(p.name for p in out.iterdir()) == ["Swakf.fmu"]  # no temporary file left


def test_a_failed_build_leaves_the_previous_fmu(tmp_path, monkeypatch):
    out = tmp_path / "fmu"
    first = build_fmu("Platform", out, binary="native", platforms="host")
    before = first.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(zipfile.ZipFile, "writestr", broken)  # the archive fails half-way
    with pytest.raises(Exception, match="disk full"):
        build_fmu("Platform", out, binary="native", platforms="host")
    assert first.read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == ["Platform.fmu"]
