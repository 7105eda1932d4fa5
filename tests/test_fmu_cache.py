"""fogcompass.fmu.cache: FMUs reused while the package's sources are unchanged; and no import circle.

The freshness check asks the package (:func:`fogcompass.fmu.build.sources_digest` of the sources
the build bundles, recorded in a stamp beside each FMU), not the folders above it.  The import
graph of the fogcompass modules, read from their sources (module- and function-level imports),
has no cycle through the demo, the scenarios or the FMU build.
"""

import ast
import importlib.util
import json
import subprocess
import sys
import zipfile

import pytest

from fogcompass.fmu import build, cache


@pytest.fixture
def fake_build(monkeypatch):
    """``build.build_fmus`` replaced by one that writes a placeholder FMU and counts the calls."""
    calls = []

    def fake(output_dir, names=build.FMU_NAMES, binary="native", platforms=None, report=None):
        calls.append((tuple(names), binary))
        for n in names:
            output_dir.mkdir(parents=True, exist_ok=True)
            (output_dir / f"{n}.fmu").write_bytes(b"placeholder " + binary.encode())
        return [output_dir / f"{n}.fmu" for n in names]

    monkeypatch.setattr(build, "build_fmus", fake)
    return calls


def test_fresh_after_a_real_build_and_reused(tmp_path):
    d, binary, note = cache.ensure_fmus(tmp_path / "fmu", names=("Platform",))
    assert binary in ("native", "pythonfmu") and (d / "Platform.fmu").is_file()
    assert zipfile.is_zipfile(d / "Platform.fmu")
    stamp = json.loads(cache.stamp_path(d, "Platform").read_text())
    assert stamp == {"fmu": "Platform", "binary": binary, "sources_sha256": build.sources_digest("Platform", binary)}
    assert cache.is_fresh(d, "Platform")
    before = (d / "Platform.fmu").stat().st_mtime_ns
    assert cache.ensure_fmus(d, names=("Platform",)) == (d, "existing", "")
    assert (d / "Platform.fmu").stat().st_mtime_ns == before  # not rebuilt
    assert not cache.is_fresh(d, "Platform", binary="shim")  # a native FMU does not serve a shim request


def test_stale_when_a_bundled_source_changes(tmp_path, fake_build, monkeypatch):
    d = tmp_path / "fmu"
    cache.ensure_fmus(d, names=("Swakf", "Platform"))
    assert fake_build == [(("Swakf", "Platform"), "native")]
    assert cache.ensure_fmus(d, names=("Swakf", "Platform"))[1] == "existing"
    real = build.sources_digest
    monkeypatch.setattr(build, "sources_digest", lambda name, binary="native": real(name, binary) + "-edited")
    assert not cache.is_fresh(d, "Swakf")
    assert cache.ensure_fmus(d, names=("Swakf", "Platform"))[1] == "native"  # rebuilt
    assert len(fake_build) == 2
    assert cache.is_fresh(d, "Swakf") and cache.is_fresh(d, "Platform")  # the new stamps match the new sources


def test_adopted_fmus_are_copies_stamped_fresh(tmp_path, fake_build):
    src = tmp_path / "build"
    cache.ensure_fmus(src, names=("Swakf", "Platform"))  # the fake build writes the two files
    d = cache.adopt_fmus(src, tmp_path / "run" / "fmu", ("Swakf", "Platform"))
    for n in ("Swakf", "Platform"):
        assert (d / f"{n}.fmu").read_bytes() == (src / f"{n}.fmu").read_bytes()
        assert cache.is_fresh(d, n)
    assert cache.ensure_fmus(d, names=("Swakf", "Platform")) == (d, "existing", "")
    assert len(fake_build) == 1  # nothing built for the adopted folder
    assert [p.name for p in d.iterdir() if p.name.endswith(".part")] == []
    with pytest.raises(ValueError, match="binary must be one of native, shim, pythonfmu, got 'x'"):
        cache.adopt_fmus(src, d, ("Swakf",), "x")


@pytest.mark.parametrize("damage", ["missing", "corrupt", "not an object", "other fmu", "fmu missing"])
def test_stale_when_the_stamp_is_missing_or_corrupt_and_rebuilt(tmp_path, fake_build, damage):
    d = tmp_path / "fmu"
    cache.ensure_fmus(d, names=("Swakf",))
    stamp = cache.stamp_path(d, "Swakf")
    if damage == "missing":
        stamp.unlink()
    elif damage == "corrupt":
        stamp.write_bytes(b"\xff{not json")
    elif damage == "not an object":
        stamp.write_text("[1, 2]")
    elif damage == "other fmu":
        stamp.write_text(json.dumps({**json.loads(stamp.read_text()), "fmu": "Platform"}))
    else:
        (d / "Swakf.fmu").unlink()
    assert not cache.is_fresh(d, "Swakf")
    assert cache.ensure_fmus(d, names=("Swakf",))[1] == "native"  # no crash: rebuilt
    assert len(fake_build) == 2 and cache.is_fresh(d, "Swakf")


def test_the_native_fallback_is_recorded_and_kept(tmp_path, monkeypatch):
    calls = []

    def fake(output_dir, names=build.FMU_NAMES, binary="native", platforms=None, report=None):
        calls.append(binary)
        if binary == "native":
            raise build.BuildError("no C compiler (simulated)")
        output_dir.mkdir(parents=True, exist_ok=True)
        for n in names:
            (output_dir / f"{n}.fmu").write_bytes(b"python build")

    monkeypatch.setattr(build, "build_fmus", fake)
    d, binary, note = cache.ensure_fmus(tmp_path / "fmu", names=("Swakf",))
    assert (binary, calls) == ("pythonfmu", ["native", "pythonfmu"])
    assert "native build unavailable: no C compiler (simulated); using the Python FMUs" in note
    assert cache.ensure_fmus(d, names=("Swakf",))[1] == "existing"


def test_is_fresh_names_a_bad_binary(tmp_path):
    with pytest.raises(ValueError, match="binary must be one of native, shim, pythonfmu, got 'cython'"):
        cache.is_fresh(tmp_path, "Swakf", binary="cython")


def test_the_digest_covers_what_the_python_build_bundles():
    sources = build.bundled_sources("FogImu", "shim")
    assert ("fogcompass.model", "signals.py") in sources and ("fogcompass.fmu", "fog_imu_fmu.py") in sources
    assert ("fogcompass.hw", "profiles/imu500.toml") in sources and ("fogcompass.fmu.shim", "fmi2_shim.c") in sources
    assert ("fogcompass.fmu", "gyrocompass_fmu.py") not in sources
    native = build.bundled_sources("Gyrocompass", "native")
    assert ("fogcompass.fmu.native", "src/fc_gyrocompass.c") in native and ("fogcompass.fmu", "contract.py") in native
    assert build.sources_digest("FogImu", "shim") != build.sources_digest("Swakf", "shim")
    with pytest.raises(build.BuildError, match="unknown FMU 'Compass'"):
        build.bundled_sources("Compass")


# --- the import graph -------------------------------------------------------------------------------
_SEEDS = ("fogcompass", "fogcompass.cli", "fogcompass.demo", "fogcompass.fmu.build", "fogcompass.fmu.cache",
          "fogcompass.fmu.cosim", "fogcompass.scenarios.runner")


def _is_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def _imports(name: str) -> set:
    """The fogcompass modules ``name`` imports anywhere in its source (module level or inside functions)."""
    spec = importlib.util.find_spec(name)
    tree = ast.parse(open(spec.origin, encoding="utf-8").read(), filename=spec.origin)
    package = name if spec.submodule_search_locations is not None else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            if t.split(".")[0] == "fogcompass" and _is_module(t):
                out.add(t)
    return out - {name}


def _graph() -> dict:
    from fogcompass.scenarios.runner import SCENARIO_NAMES

    todo = list(_SEEDS) + [f"fogcompass.scenarios.{n}" for n in SCENARIO_NAMES]
    graph = {}
    while todo:
        name = todo.pop()
        if name in graph:
            continue
        graph[name] = _imports(name)
        todo += sorted(graph[name] - set(graph))
    return graph


def _cycles(graph: dict) -> list:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_reader_sees_function_level_imports():
    graph = _graph()
    assert "fogcompass.fmu.cache" in graph["fogcompass.scenarios.runner"]  # imported inside Context.fmus
    assert "fogcompass.scenarios.rapid_startup" in graph["fogcompass.demo"]  # imported inside run_demo
    assert "fogcompass.demo" not in graph["fogcompass.scenarios.runner"]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle_through_the_demo_the_scenarios_or_the_fmu_build():
    watched = ("fogcompass.demo", "fogcompass.scenarios", "fogcompass.fmu.build", "fogcompass.fmu.cache")
    bad = [c for c in _cycles(_graph()) if any(m == w or m.startswith(w + ".") for m in c for w in watched)]
    assert bad == []


def test_importing_the_demo_does_not_load_the_scenarios():
    code = "import sys, fogcompass.demo; print(sorted(m for m in sys.modules if m.startswith('fogcompass.scenarios')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]"
