"""Scenario runner: ``fogcompass scenario list`` / ``fogcompass scenario run NAME``.

A scenario is a module in this package with ``NAME``, ``TITLE``, ``DESCRIPTION``
and ``run(ctx) -> ScenarioResult``.  The runner gives it a :class:`Context`
(output folder, quick flag, seed count, a deterministic parallel ``map`` over
worker processes or a dask cluster, the paper's numbers, the FMUs) and writes
what it returns:

====================  ================================================================
``DIR/results.json``  every number of the result (plus run metadata)
``DIR/*.csv``         the tables (one file per table)
``DIR/*.png``         the figures (written by the scenario)
``DIR/report.md``     the report: each result beside the paper's number (with the unit
                      reading used) and beside the physical bound
====================  ================================================================

``DIR`` holds one run of one scenario (default ``out/scenarios/NAME``).  The run is written into a
hidden sibling folder and published as one folder rename (a swap on Linux): a failed, interrupted
or killed run leaves the previous run as it was, and a reader never sees two runs mixed.  A run
folder carries ``.fogcompass-run.json`` (the scenario and every file it wrote); a run replaces only
a run of the same scenario, and refuses a folder that holds anything else (another scenario's run,
the parent of several runs, files of the user's) before it starts.  The FMUs the runs build are kept
beside the run folders, in ``.fogcompass-fmu`` (one build for every scenario of a parent folder).

Determinism: tasks carry their own seeds (``Context.task_seed``); ``map``
returns results in task order, so the numbers do not depend on the worker
count or on dask.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fogcompass.console import Progress  # the progress bar of Context.map; the scenarios take it from here too
from fogcompass.atomic import make_folder_like_a_plain_mkdir, replace_folder
from fogcompass.datafile import write_columns_csv

__all__ = ["SCENARIO_NAMES", "Context", "ScenarioResult", "run_scenario", "list_scenarios", "load_paper_results",
           "check_run_folder", "RUN_MANIFEST", "FMU_CACHE"]

#: the folder beside the run folders that holds the FMUs the runs build (``fmu/``, ``fmu-python/``), reused by every
#: run whose output folder is in the same parent while up to date (the tasks of a run keep their paths)
FMU_CACHE = ".fogcompass-fmu"
#: the file that marks a folder as one scenario run (the scenario and every file of the run)
RUN_MANIFEST = ".fogcompass-run.json"
#: what a run folder written before the manifest existed may hold (it is replaced when it is a run of the same scenario)
_LEGACY_SUFFIXES = (".csv", ".png", ".md", ".json")
_LEGACY_FOLDERS = ("fmu", "fmu-python")

SCENARIO_NAMES = ("rapid_startup", "turntable_36", "noise_table", "moored_ship", "two_position", "hardware_replay",
                  "rotation_startup", "imo_dynamic")
_HERE = Path(__file__).resolve().parent


def load_paper_results() -> dict:
    """The paper's numbers (``paper_results.json``, with its provenance)."""
    return json.loads((_HERE / "paper_results.json").read_text(encoding="utf-8"))


@dataclass
class Context:
    """What a scenario gets from the runner."""

    out_dir: Path
    quick: bool = False
    #: where the FMUs are built and kept between runs (default: ``out_dir``)
    fmu_root: Path | None = None
    seeds: int | None = None
    workers: int = 1
    seed: int = 0
    dask_address: str | None = None
    paper: dict = field(default_factory=load_paper_results)
    _fmu_dir: Path | None = None
    _python_fmu_dir: Path | None = None

    def n_seeds(self, full: int, quick: int) -> int:
        """Seeds to use: ``--seeds`` if given, else ``quick`` or ``full``."""
        if self.seeds is not None:
            return int(self.seeds)
        return quick if self.quick else full

    def task_seed(self, *keys) -> np.random.SeedSequence:
        """Independent seed for a task identified by integers ``keys``."""
        return np.random.SeedSequence([int(self.seed), *(int(k) for k in keys)])

    def map(self, func, tasks, label: str = "tasks") -> list:
        """``[func(t) for t in tasks]`` in parallel (processes or dask), results in task order."""
        tasks = list(tasks)
        progress = Progress(label, len(tasks))
        if self.dask_address:
            from dask.distributed import Client, as_completed

            with Client(self.dask_address) as client:
                futures = client.map(func, tasks, pure=False)
                index = {f.key: i for i, f in enumerate(futures)}
                out = [None] * len(tasks)
                for fut in as_completed(futures):
                    out[index[fut.key]] = fut.result()
                    progress.update()
                return out
        if self.workers <= 1 or len(tasks) <= 1:
            from threadpoolctl import threadpool_limits

            out = []
            with threadpool_limits(limits=1):
                for t in tasks:
                    out.append(func(t))
                    progress.update()
            return out
        from fogcompass.model.parallel import process_pool

        out = []
        with process_pool(self.workers) as pool:
            chunk = max(1, len(tasks) // (8 * self.workers))
            for res in pool.map(func, tasks, chunksize=chunk):
                out.append(res)
                progress.update()
        return out

    def fmus(self, python: bool = False) -> Path:
        """The FMUs, built once per run into ``fmu_root/fmu`` (``fmu_root`` defaults to ``out_dir``; the runner's is
        :data:`FMU_CACHE` beside the run folder; reused if up to date): the native build, or with ``python`` the
        Python build (``fmu_root/fmu-python``; the FogImu's serial/replay sources)."""
        from fogcompass.fmu.build import FMU_NAMES
        from fogcompass.fmu.cache import ensure_fmus

        names = FMU_NAMES
        root = Path(self.fmu_root or self.out_dir)
        if python:
            if self._python_fmu_dir is None:
                self._python_fmu_dir, _, _ = ensure_fmus(root / "fmu-python", names=names, binary="shim")
            return self._python_fmu_dir
        if self._fmu_dir is None:
            self._fmu_dir, _, _ = ensure_fmus(root / "fmu", names=names)
        return self._fmu_dir


@dataclass
class ScenarioResult:
    """What a scenario returns.

    results : dict of plain Python values (JSON-able), the scenario's numbers
    tables : dict name -> {column: sequence} (written as name.csv)
    figures : list of Path (PNG files already written into ctx.out_dir)
    report : str, the Markdown body (the runner adds the header)
    """

    results: dict
    tables: dict = field(default_factory=dict)
    figures: list = field(default_factory=list)
    report: str = ""


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    return x


def list_scenarios() -> list:
    """(name, title, description) of every scenario."""
    out = []
    for name in SCENARIO_NAMES:
        mod = importlib.import_module(f"fogcompass.scenarios.{name}")
        out.append((name, mod.TITLE, mod.DESCRIPTION))
    return out


def run_scenario(name: str, out_dir, quick: bool = False, seeds: int | None = None, workers: int = 1,
                 seed: int = 0, dask_address: str | None = None) -> ScenarioResult:
    """Run one scenario and write its files into ``out_dir``."""
    if name not in SCENARIO_NAMES:
        raise ValueError(f"scenario must be one of {', '.join(SCENARIO_NAMES)}, got {name!r}")
    if seeds is not None and (not isinstance(seeds, int) or seeds < 1):
        raise ValueError(f"seeds must be an integer >= 1, got {seeds!r}")
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    from fogcompass.model.parallel import max_workers

    if workers > max_workers():
        raise ValueError(f"workers = {workers} is more than {max_workers()} (4 per CPU of this machine, at least 8): "
                         "more processes only oversubscribe the cores")
    out_dir = Path(os.path.realpath(out_dir))
    check_run_folder(out_dir, name)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    mod = importlib.import_module(f"fogcompass.scenarios.{name}")
    # everything is written into a staging folder beside out_dir and published as one folder rename only when the
    # whole run succeeded: a failed or interrupted run leaves the previous results as they were
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".part", dir=out_dir.parent))
    try:
        ctx = Context(out_dir=staging, fmu_root=out_dir.parent / FMU_CACHE, quick=quick, seeds=seeds, workers=workers,
                      seed=seed, dask_address=dask_address)
        t0 = time.monotonic()
        result = mod.run(ctx)
        wall = time.monotonic() - t0
        meta = {"scenario": name, "title": mod.TITLE, "quick": quick, "seeds": seeds, "workers": workers,
                "seed": seed, "dask": dask_address is not None, "wall_time_s": round(wall, 2),
                "paper": ctx.paper.get("source"), "figures": [Path(f).name for f in result.figures],
                "tables": [f"{t}.csv" for t in result.tables]}
        (staging / "results.json").write_text(
            json.dumps(_jsonable({"meta": meta, "results": result.results}), indent=2, allow_nan=False) + "\n",
            encoding="utf-8")
        for tname, cols in result.tables.items():
            write_columns_csv(staging / f"{tname}.csv", {k: np.asarray(v, dtype=float) for k, v in cols.items()},
                              fmt="%.10g")
        header = (f"# {mod.TITLE}\n\n{mod.DESCRIPTION}\n\n"
                  f"Run: `fogcompass scenario run {name}{' --quick' if quick else ''}"
                  f"{'' if seeds is None else f' --seeds {seeds}'}` (seed {seed}, {workers} worker(s), "
                  f"{wall:.1f} s). Paper: {ctx.paper.get('source')}.\n\n")
        files = "\n\nFiles: " + ", ".join([f"`{Path(f).name}`" for f in result.figures] +
                                          [f"`{t}.csv`" for t in result.tables] + ["`results.json`"]) + "\n"
        (staging / "report.md").write_text(header + result.report.strip() + files, encoding="utf-8")
        listed = sorted(str(f.relative_to(staging)) for f in staging.rglob("*") if f.is_file() or f.is_symlink())
        (staging / RUN_MANIFEST).write_text(json.dumps({"scenario": name, "files": listed}, indent=1) + "\n",
                                            encoding="utf-8")
        make_folder_like_a_plain_mkdir(staging)  # mkdtemp makes it 0700
        check_run_folder(out_dir, name)  # again: another process may have written there meanwhile
        replace_folder(staging, out_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    result.figures = [out_dir / Path(f).resolve().relative_to(staging.resolve()) if _inside(f, staging) else Path(f)
                      for f in result.figures]
    return result


def check_run_folder(out_dir, name: str) -> None:
    """Refuse (ValueError naming it) an output folder that a run of scenario ``name`` may not replace: one that is
    a file, or holds anything but one earlier run of the same scenario."""
    out_dir = Path(out_dir)
    if not out_dir.exists():
        if out_dir.is_symlink():
            raise ValueError(f"output folder {out_dir} is a dangling link")
        return
    if not out_dir.is_dir():
        raise ValueError(f"output folder {out_dir} is a file, not a folder")
    entries = sorted(p.name for p in out_dir.iterdir())
    if not entries:
        return
    hint = f"remove it or choose another folder with -o (default out/scenarios/{name})"
    manifest = out_dir / RUN_MANIFEST
    if manifest.is_file():
        try:
            info = json.loads(manifest.read_text(encoding="utf-8"))
            owner, files = info["scenario"], set(info["files"])
            if not isinstance(owner, str):
                raise TypeError("scenario is not a name")
        except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
            raise ValueError(f"output folder {out_dir}: its {RUN_MANIFEST} is damaged ({exc}); {hint}") from None
        if owner != name:
            raise ValueError(f"output folder {out_dir} holds a run of scenario {owner!r}, not {name!r}: a folder "
                             f"holds one run; {hint}")
        files.add(RUN_MANIFEST)
        for f in sorted(out_dir.rglob("*")):
            rel = str(f.relative_to(out_dir))
            if (f.is_file() or f.is_symlink()) and rel not in files:
                raise ValueError(f"output folder {out_dir} holds {rel!r}, which is not a file of its {name} run; "
                                 f"{hint}")
        return
    # a run written before the manifest existed: results.json of the same scenario, and only what a run writes
    try:
        owner = json.loads((out_dir / "results.json").read_text(encoding="utf-8"))["meta"]["scenario"]
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError):
        owner = None
    if owner is None and all(e in _LEGACY_FOLDERS and (out_dir / e).is_dir() for e in entries):
        return  # only the FMU folders of an earlier (or interrupted) run
    if owner is None:
        kind = "runs of other scenarios" if any((out_dir / e / "results.json").is_file() for e in entries) \
            else "files that are not a scenario run"
        raise ValueError(f"output folder {out_dir} holds {kind} ({', '.join(entries[:5])}"
                         f"{', ...' if len(entries) > 5 else ''}): a folder holds one run; {hint}")
    if owner != name:
        raise ValueError(f"output folder {out_dir} holds a run of scenario {owner!r}, not {name!r}: a folder holds "
                         f"one run; {hint}")
    for e in entries:
        p = out_dir / e
        if not ((p.is_dir() and e in _LEGACY_FOLDERS) or (p.is_file() and e.endswith(_LEGACY_SUFFIXES))):
            raise ValueError(f"output folder {out_dir} holds {e!r}, which is not a file of a {name} run; {hint}")


def _inside(path, folder) -> bool:
    try:
        Path(path).resolve().relative_to(Path(folder).resolve())
        return True
    except ValueError:
        return False
