"""Portable FMU binaries: linux64 for glibc 2.17, win64 run under wine, darwin64 universal, sources inside.

One ``fogcompass build-fmus`` (every platform with a compiler here) is checked by reading the
binaries back (ELF version needs, PE imports, Mach-O load commands; cross-checked against binutils
where present), by running the win64 binaries in a cross-compiled C host under wine against the
linux64 ones, by running the linux64 ones from a fresh copy with an empty environment, and by
compiling the FMU's sources again (its CMakeLists.txt, and fmpy's source-FMU build).

A machine without MinGW-w64/zig, wine or cmake skips those tests with the reason printed; CI
installs them and sets FOGCOMPASS_REQUIRE_TOOLS so they cannot skip there.
"""

from __future__ import annotations

import os
import platform as pyplatform
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from fogcompass.fmu.build import FMU_NAMES, build_fmus
from fogcompass.fmu.cosim import chain_spec, run_system
from fogcompass.fmu.native import COMMON_CFLAGS, NativeBuildError, binfmt, plan_platforms, source_files, stage_sources
from fogcompass.fmu.native import platforms as plat
from fogcompass.fmu.native.host import compile_host, find_wine, host_script, parse_output, run_host
from needs import assert_compliant, compliance_checker, marks_users, require_tool

REPO = Path(__file__).resolve().parents[1]
#: the wine prefix is kept between runs (creating one takes seconds)
WINEPREFIX = REPO / "build" / "wine-prefix"

pytestmark = pytest.mark.fmu  # every test here builds FMUs (for each platform: not the session's host build)


@pytest.fixture(scope="module")
@marks_users("slow")
def portable(tmp_path_factory):
    """All four FMUs with every platform that has a compiler here; (folder, report)."""
    d = tmp_path_factory.mktemp("portable")
    report = {}
    build_fmus(d / "fmu", report=report)
    return d / "fmu", report


def _built(report, platform) -> bool:
    return all(any(r.platform == platform and r.built for r in items) for items in report.values())


def _require_platform(report, platform):
    tool = {"linux64": "cc", "win64": "mingw", "darwin64": "zig"}[platform]
    require_tool(tool, _built(report, platform), f"no {platform} compiler here: {plat.HINTS[platform]}")


def _binaries(fmu_dir, platform, dest):
    """(name, path) of each FMU's ``platform`` binary, extracted under ``dest``."""
    for name in FMU_NAMES:
        with zipfile.ZipFile(Path(fmu_dir) / f"{name}.fmu") as z:
            yield name, Path(z.extract(plat.library_name(name, platform), dest))


def _spec(fmu_dir, step=1.0, stop=60.0):
    """The static chain of the C-host tests: all four FMUs."""
    spec = chain_spec(fmu_dir, heading_deg=57.0, pitch_deg=1.0, roll_deg=-0.5, seed=12, step=step, stop=stop,
                      compass={"update_interval_s": 1.0})
    spec.fmus["filter"] = Path(fmu_dir) / "Swakf.fmu"
    spec.connections += [("imu", f"gyro_{a}_deg_h", "filter", f"gyro_{a}_deg_h") for a in "xyz"]
    spec.connections.append(("imu", "samples_in_step", "filter", "samples_in_step"))
    spec.parameters += [("filter", "method", "swakf"), ("filter", "start_s", 20.0)]
    spec.records = [("compass", "heading_deg"), ("compass", "heading_sigma_deg"), ("compass", "pitch_deg"),
                    ("compass", "roll_deg"), ("filter", "filtered_x_deg_h"), ("filter", "filtered_z_deg_h"),
                    ("imu", "gyro_x_deg_h"), ("imu", "accel_z_m_s2"), ("platform", "heading_deg")]
    return spec


def _run(fmu_dir, work, platform, exe, step=1.0, stop=60.0):
    work.mkdir(parents=True, exist_ok=True)
    script = work / "system.txt"
    script.write_text(host_script(_spec(fmu_dir, step, stop), work / "unzip", platform=platform, trace=True),
                      encoding="utf-8")
    proc = run_host(exe, script, platform=platform, wineprefix=WINEPREFIX, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    results, rows = parse_output(proc.stdout)
    return results, np.array(rows)


# --- what each FMU carries --------------------------------------------------------------------------------
def test_each_fmu_carries_its_binaries_and_sources_and_validates(portable):
    fmu_dir, report = portable
    built = [p for p in plat.PLATFORMS if _built(report, p)]
    assert "linux64" in built
    for name in FMU_NAMES:
        path = fmu_dir / f"{name}.fmu"
        assert validate_fmu(str(path)) == []
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
        for p in plat.PLATFORMS:
            assert (plat.library_name(name, p) in names) == (p in built), (name, p)
        md = read_model_description(str(path))
        listed = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
        assert listed == source_files(name)
        assert {f"sources/{f}" for f in listed} <= names
        assert {"sources/CMakeLists.txt", "sources/fmi2Functions.h", "sources/fc_vars.h"} <= names
        assert md.coSimulation.needsExecutionTool is False


def test_compliance_checker_is_clean_on_the_portable_fmus(portable, tmp_path):
    """With three platforms and sources inside, still 0 warnings and 0 errors (when the checker is here)."""
    fmu_dir, _ = portable
    checker = compliance_checker()
    require_tool("fmuCheck", checker is not None, "FMI Compliance Checker not found (not in any package registry; "
                 "build it from modelica-tools/FMUComplianceChecker and set FMUCHECK)")
    for name in FMU_NAMES:
        assert_compliant(checker, fmu_dir / f"{name}.fmu", tmp_path)


# --- linux64 --------------------------------------------------------------------------------------------
def _objdump(*args):
    exe = shutil.which("objdump")
    return subprocess.run([exe, *args], capture_output=True, text=True, check=True).stdout if exe else None


def test_linux64_binaries_need_only_libc_libm_and_glibc_2_17(portable, tmp_path):
    fmu_dir, _ = portable
    for name, so in _binaries(fmu_dir, "linux64", tmp_path):
        info = binfmt.read_elf(so)
        assert set(info.needed) <= {"libc.so.6", "libm.so.6"}, info.needed
        assert info.max_glibc <= plat.GLIBC_MAX, info.version_needs
        assert set(info.exports) == plat.FMI2_CS_FUNCTIONS  # nothing else visible
        dump = _objdump("-T", "-p", str(so))
        if dump is not None:  # binutils reads the same needs
            assert sorted(re.findall(r"NEEDED\s+(\S+)", dump)) == sorted(info.needed)
            theirs = set(re.findall(r"\b(GLIBC_[0-9.]+)\b", dump))
            assert theirs == {v for vs in info.version_needs.values() for v in vs}


def test_the_glibc_check_refuses_a_binary_linked_against_the_new_math_symbols(tmp_path):
    """Without the GLIBC_2.2.5 pins this machine's libm binds exp/log/pow at GLIBC_2.29: the check says so."""
    libc, version = pyplatform.libc_ver()
    require_tool("glibc>=2.29", libc == "glibc" and tuple(map(int, version.split(".")[:2])) >= (2, 29),
                 f"this libc ({libc} {version}) has no newer math symbols to refuse")
    src = tmp_path / "sources"
    stage_sources("Gyrocompass", src)
    tc = plat.Toolchain("linux64", "cc", [[shutil.which("cc") or shutil.which("gcc")]], [[]])
    with pytest.raises(plat.PlatformError, match=r"needs glibc symbol versions GLIBC_2\.\d+.*newer than 2\.17"):
        plat.compile_platform(tc, "Gyrocompass", [src / f for f in source_files("Gyrocompass")], [src],
                              ("-std=c99", "-O2"), tmp_path / "out")


def test_linux64_chain_runs_from_a_fresh_copy_with_an_empty_environment(portable, tmp_path_factory):
    """The C host loads every FMU from a copy in a fresh folder, env -i, the build folder moved away."""
    fmu_dir, _ = portable
    fresh = tmp_path_factory.mktemp("fresh")
    for name in FMU_NAMES:
        shutil.copy2(fmu_dir / f"{name}.fmu", fresh / f"{name}.fmu")
    ref = run_system(_spec(fresh))
    exe = compile_host(fresh / "host")
    hidden = fmu_dir.with_name(fmu_dir.name + ".moved")
    fmu_dir.rename(hidden)
    try:
        results, rows = _run(fresh, fresh / "run", "linux64", exe)
    finally:
        hidden.rename(fmu_dir)
    assert rows.shape == (61, 1 + len(_spec(fresh).records))
    for label, value in results.items():
        assert value == pytest.approx(ref[label][-1], rel=1e-12, abs=1e-12), label


# --- win64 ----------------------------------------------------------------------------------------------
def test_win64_dlls_import_only_system_dlls(portable, tmp_path):
    fmu_dir, report = portable
    _require_platform(report, "win64")
    for name, dll in _binaries(fmu_dir, "win64", tmp_path):
        info = binfmt.read_pe(dll)
        assert info.machine == binfmt.IMAGE_FILE_MACHINE_AMD64 and info.is_dll
        assert all(d.lower() in plat.WIN64_SYSTEM_DLLS or d.lower().startswith("api-ms-win-crt-")
                   for d in info.imports), info.imports
        assert set(info.exports) == plat.FMI2_CS_FUNCTIONS
        objdump = shutil.which("x86_64-w64-mingw32-objdump")
        if objdump:  # binutils reads the same import table
            out = subprocess.run([objdump, "-p", str(dll)], capture_output=True, text=True, check=True).stdout
            assert re.findall(r"DLL Name: (\S+)", out) == info.imports


def test_win64_chain_under_wine_equals_linux64(portable, tmp_path):
    """A cross-compiled C host runs the four win64 binaries under wine: the outputs equal linux64's to 1e-12."""
    fmu_dir, report = portable
    _require_platform(report, "win64")
    require_tool("wine", find_wine() is not None, "wine is not installed (Debian/Ubuntu: apt-get install wine64)")
    linux = _run(fmu_dir, tmp_path / "linux", "linux64", compile_host(tmp_path / "host_linux"))
    windows = _run(fmu_dir, tmp_path / "win", "win64", compile_host(tmp_path / "host_win", platform="win64"))
    assert windows[1].shape == linux[1].shape == (61, 1 + len(_spec(fmu_dir).records))
    np.testing.assert_allclose(windows[1], linux[1], rtol=1e-12, atol=1e-12)
    assert windows[0].keys() == linux[0].keys()
    for label in linux[0]:
        assert windows[0][label] == pytest.approx(linux[0][label], rel=1e-12, abs=1e-12), label


def test_win64_fmu_error_reaches_the_host_under_wine(portable, tmp_path):
    """fmi2Error and its log message come through wine with the host's exit code."""
    fmu_dir, report = portable
    _require_platform(report, "win64")
    require_tool("wine", find_wine() is not None, "wine is not installed (Debian/Ubuntu: apt-get install wine64)")
    exe = compile_host(tmp_path / "host", platform="win64")
    spec = chain_spec(fmu_dir, stop=5.0, compass={"latitude_deg": 85.0})
    script = tmp_path / "bad.txt"
    script.write_text(host_script(spec, tmp_path / "unzip", platform="win64"), encoding="utf-8")
    proc = run_host(exe, script, platform="win64", wineprefix=WINEPREFIX, timeout=600)
    assert proc.returncode == 3, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "latitude_deg = 85 is outside the usable range" in proc.stdout


# --- darwin64 -------------------------------------------------------------------------------------------
def test_darwin64_dylibs_are_universal_with_rpath_and_pinned_macos(portable, tmp_path):
    fmu_dir, report = portable
    _require_platform(report, "darwin64")
    for name, dylib in _binaries(fmu_dir, "darwin64", tmp_path):
        slices = binfmt.read_macho(dylib)
        assert sorted(s.arch for s in slices) == ["arm64", "x86_64"]
        for s in slices:
            assert s.filetype == 6  # MH_DYLIB
            assert s.install_name == f"@rpath/{name}.dylib"
            assert s.dylibs == ["/usr/lib/libSystem.B.dylib"]
            assert {f"_{f}" for f in plat.FMI2_CS_FUNCTIONS} <= set(s.exports)
        minos = {s.arch: s.min_macos for s in slices}
        assert minos == {"x86_64": (10, 13, 0), "arm64": (11, 0, 0)}
        assert next(s for s in slices if s.arch == "arm64").code_signature
        if shutil.which("file"):  # file(1) agrees
            out = subprocess.run(["file", "-b", str(dylib)], capture_output=True, text=True).stdout
            assert "universal binary with 2 architectures" in out


# --- sources --------------------------------------------------------------------------------------------
def _cmake():
    return shutil.which("cmake")


def _with_linux64_binaries(fmu_dir, libs: dict, dest) -> Path:
    """Copies of the FMUs in ``dest`` whose linux64 binary is ``libs[name]`` (other binaries dropped)."""
    dest.mkdir(parents=True)
    for name, lib in libs.items():
        with zipfile.ZipFile(Path(fmu_dir) / f"{name}.fmu") as zin, \
                zipfile.ZipFile(dest / f"{name}.fmu", "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                if not item.filename.startswith("binaries/"):
                    zout.writestr(item, zin.read(item.filename))
            zout.write(lib, plat.library_name(name, "linux64"))
    return dest


def test_sources_rebuilt_with_their_cmakelists_compute_the_same_numbers(portable, tmp_path):
    """Unpack each FMU, build its library from sources/ alone with CMake: the chain is unchanged."""
    fmu_dir, _ = portable
    require_tool("cmake", _cmake() is not None, "cmake is not installed (pip install cmake)")
    libs = {}
    for name in FMU_NAMES:
        unzip = tmp_path / name
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            z.extractall(unzip, members=[n for n in z.namelist() if n.startswith("sources/")])
        build = tmp_path / f"build_{name}"
        for argv in ([_cmake(), "-S", str(unzip / "sources"), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release"],
                     [_cmake(), "--build", str(build)]):
            proc = subprocess.run(argv, capture_output=True, text=True)
            assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
        libs[name] = build / f"{name}.so"
    rebuilt = _with_linux64_binaries(fmu_dir, libs, tmp_path / "rebuilt")
    exe = compile_host(tmp_path / "host")
    shipped = _run(fmu_dir, tmp_path / "run_shipped", "linux64", exe)
    again = _run(rebuilt, tmp_path / "run_rebuilt", "linux64", exe)
    np.testing.assert_allclose(again[1], shipped[1], rtol=1e-12, atol=1e-12)


def test_zig_linux64_route_makes_glibc_2_17_binaries_with_the_same_numbers(portable, tmp_path):
    """Where the system compiler cannot serve (another host, musl), zig targets x86_64-linux-gnu.2.17."""
    fmu_dir, _ = portable
    require_tool("zig", plat.find_zig() is not None, "zig is not installed (pip install ziglang)")
    tc = plat.find_toolchain("linux64", host="darwin64")  # as on a machine that is not linux64
    assert tc.kind == "zig" and tc.flags == [["-target", "x86_64-linux-gnu.2.17"]]
    libs = {}
    for name in FMU_NAMES:
        src = tmp_path / name / "sources"
        stage_sources(name, src)
        libs[name] = plat.compile_platform(tc, name, [src / f for f in source_files(name)], [src],
                                           COMMON_CFLAGS, tmp_path / name / "out")
        info = binfmt.read_elf(libs[name])
        assert info.max_glibc <= plat.GLIBC_MAX and set(info.needed) <= {"libc.so.6", "libm.so.6"}
    zigs = _with_linux64_binaries(fmu_dir, libs, tmp_path / "zig")
    exe = compile_host(tmp_path / "host")
    shipped = _run(fmu_dir, tmp_path / "run_shipped", "linux64", exe)
    ours = _run(zigs, tmp_path / "run_zig", "linux64", exe)
    np.testing.assert_allclose(ours[1], shipped[1], rtol=1e-12, atol=1e-12)


def test_fmpy_compiles_the_source_fmu_from_its_source_file_list(portable, tmp_path):
    """fmpy's source-FMU build (CoSimulation/SourceFiles) makes a Platform binary that runs like the shipped one."""
    from fmpy import extract, simulate_fmu
    from fmpy.build import build_platform_binary

    fmu_dir, _ = portable
    require_tool("cmake", _cmake() is not None, "cmake is not installed (pip install cmake)")
    unzip = Path(extract(str(fmu_dir / "Platform.fmu"), unzipdir=str(tmp_path / "Platform")))
    shutil.rmtree(unzip / "binaries")
    (tmp_path / "build").mkdir()
    build_platform_binary(unzip, build_dir=tmp_path / "build")
    assert (unzip / "binaries" / "linux64" / "Platform.so").is_file()
    settings = dict(start_values={"heading_deg": 33.0, "pitch_deg": 2.0}, stop_time=5.0, output_interval=1.0,
                    output=["heading_deg", "pitch_deg", "roll_deg"])
    ours = simulate_fmu(str(unzip), **settings)
    shipped = simulate_fmu(str(fmu_dir / "Platform.fmu"), **settings)
    for col in ("heading_deg", "pitch_deg", "roll_deg"):
        np.testing.assert_array_equal(ours[col], shipped[col])


# --- compilers found, not assumed -----------------------------------------------------------------------
def test_missing_cross_compilers_are_skipped_with_how_to_get_them(tmp_path, monkeypatch):
    """With only the C compiler on PATH and no zig: linux64 is built, win64/darwin64 are skipped with the fix."""
    cc = shutil.which("gcc") or shutil.which("cc")
    require_tool("cc", cc is not None, "no C compiler")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("as", "ld"):  # what gcc runs
        if shutil.which(tool):
            os.symlink(shutil.which(tool), bin_dir / tool)
    os.symlink(cc, bin_dir / "cc")
    monkeypatch.setenv("PATH", str(bin_dir))
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("FOGCOMPASS_ZIG", "none")
    assert plat.find_toolchain("win64") is None and plat.find_toolchain("darwin64") is None
    report = {}
    (path,) = build_fmus(tmp_path / "fmu", names=["Platform"], report=report)
    assert [(r.platform, r.built) for r in report["Platform"]] == [("linux64", True), ("win64", False),
                                                                   ("darwin64", False)]
    assert "apt-get install gcc-mingw-w64-x86-64" in report["Platform"][1].detail
    assert "pip install ziglang" in report["Platform"][2].detail
    with zipfile.ZipFile(path) as z:
        assert [n for n in z.namelist() if n.startswith("binaries/")] == ["binaries/linux64/Platform.so"]
    with pytest.raises(NativeBuildError, match=r"no compiler for win64 here: install the MinGW-w64"):
        plan_platforms("win64,linux64")


def test_build_fmus_cli_platform_choice_and_bad_value(tmp_path):
    run = [sys.executable, "-m", "fogcompass", "build-fmus", "-o", str(tmp_path), "--fmu", "Platform"]
    bad = subprocess.run([*run, "--platforms", "linux64,beos"], capture_output=True, text=True)
    assert bad.returncode == 2
    assert "platforms must be 'auto', 'host' or a comma-separated list of linux64, win64, darwin64" in bad.stderr
    assert not (tmp_path / "Platform.fmu").exists()
    ok = subprocess.run([*run, "--platforms", "host"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert "linux64: " in ok.stdout and "validate_fmu: 0 problem(s)" in ok.stdout
    with zipfile.ZipFile(tmp_path / "Platform.fmu") as z:
        assert [n for n in z.namelist() if n.startswith("binaries/")] == ["binaries/linux64/Platform.so"]


# --- the binary readers ---------------------------------------------------------------------------------
def test_binary_readers_name_the_file_and_the_problem(tmp_path):
    junk = tmp_path / "junk.so"
    junk.write_bytes(b"\x7fELF\x02\x01" + b"\0" * 10)
    with pytest.raises(binfmt.BinaryFormatError, match=r"junk\.so: truncated ELF header"):
        binfmt.read_elf(junk)
    text = tmp_path / "text.dll"
    text.write_text("not a DLL")
    with pytest.raises(binfmt.BinaryFormatError, match=r"text\.dll: not a PE file"):
        binfmt.read_pe(text)
    with pytest.raises(binfmt.BinaryFormatError, match=r"text\.dll: slice at byte 0 is not a 64-bit"):
        binfmt.read_macho(text)
    with pytest.raises(plat.PlatformError, match=r"the linux64 binary of X cannot be read: .*text\.dll: not an ELF"):
        plat.check_binary(text, "linux64", "X")


def test_universal_file_keeps_each_slice_byte_for_byte(portable, tmp_path):
    """Split the universal dylib by its fat header, join the slices again: the same file."""
    fmu_dir, report = portable
    _require_platform(report, "darwin64")
    with zipfile.ZipFile(fmu_dir / "FogImu.fmu") as z:
        data = z.read(plat.library_name("FogImu", "darwin64"))
    fat = tmp_path / "FogImu.dylib"
    fat.write_bytes(data)
    thin = []
    for i, s in enumerate(binfmt.read_macho(fat)):
        p = tmp_path / f"slice{i}.dylib"
        p.write_bytes(data[s.offset:s.offset + s.size])
        thin.append(p)
    assert binfmt.write_universal(thin, tmp_path / "again.dylib").read_bytes() == data
    with pytest.raises(binfmt.BinaryFormatError, match="two slices of the same architecture"):
        binfmt.write_universal([thin[0], thin[0]], tmp_path / "twice.dylib")
