"""FMUs built once and reused while their sources are unchanged (the demo's and the scenarios' FMU folders).

:func:`ensure_fmus` builds the FMUs a run needs unless the folder already holds them fresh.  Freshness
asks the package, not the file system around it: beside each ``NAME.fmu`` a small stamp
``NAME.fmu.sources.json`` (written atomically, after the FMU) records the binary built and the
:func:`fogcompass.fmu.build.sources_digest` of the sources that went into it; the FMU is fresh while
the file exists and the stamp's digest equals the digest of the installed sources.  A missing,
unreadable or corrupt stamp makes the FMU stale: it is rebuilt.
"""

from __future__ import annotations

import json
from pathlib import Path

from fogcompass.atomic import write_text
from fogcompass.fmu import build
from fogcompass.atomic import make_like_a_plain_write

__all__ = ["STAMP_SUFFIX", "adopt_fmus", "ensure_fmus", "is_fresh", "stamp_path"]

#: appended to the FMU's file name to name its stamp
STAMP_SUFFIX = ".sources.json"
#: a requested binary -> the binaries whose FMUs serve it (``native`` falls back to ``pythonfmu`` where
#: no C compiler is found, and that build is then kept)
_SERVES = {"native": ("native", "pythonfmu"), "shim": ("shim",), "pythonfmu": ("pythonfmu",)}


def stamp_path(fmu_dir, name: str) -> Path:
    """The stamp beside ``fmu_dir/NAME.fmu``."""
    return Path(fmu_dir) / f"{name}.fmu{STAMP_SUFFIX}"


def _read_stamp(fmu_dir, name: str) -> dict | None:
    try:
        stamp = json.loads(stamp_path(fmu_dir, name).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return stamp if isinstance(stamp, dict) else None


def _write_stamp(fmu_dir, name: str, binary: str, digest: str) -> None:
    stamp = {"fmu": name, "binary": binary, "sources_sha256": digest}
    write_text(stamp_path(fmu_dir, name), json.dumps(stamp, indent=1) + "\n")


def is_fresh(fmu_dir, name: str, binary: str = "native") -> bool:
    """Whether ``fmu_dir/NAME.fmu`` exists and its stamp matches the installed sources of a ``binary`` build.

    Parameters
    ----------
    fmu_dir : path
        Folder of the FMUs.
    name : str
        An FMU name (:data:`fogcompass.fmu.build.FMU_NAMES`).
    binary : str
        The binary asked for (:data:`fogcompass.fmu.build.BINARIES`).
    """
    if binary not in _SERVES:
        raise ValueError(f"binary must be one of {', '.join(_SERVES)}, got {binary!r}")
    if not (Path(fmu_dir) / f"{name}.fmu").is_file():
        return False
    stamp = _read_stamp(fmu_dir, name)
    if stamp is None or stamp.get("fmu") != name or stamp.get("binary") not in _SERVES[binary]:
        return False
    return stamp.get("sources_sha256") == build.sources_digest(name, stamp["binary"])


def ensure_fmus(fmu_dir, names=("Platform", "FogImu", "Gyrocompass"), binary: str = "native") -> tuple:
    """Build the FMUs ``names`` into ``fmu_dir`` unless all are fresh (:func:`is_fresh`).

    ``binary="native"`` (default): the C FMUs; without a C compiler the Python build (pythonfmu's
    stock binary) is used instead and the note says so.  ``binary="shim"``: the Python build
    behind the fogcompass shim (what the FogImu's serial/replay sources need).

    Returns
    -------
    tuple of (Path, str, str)
        The folder, the binary built (``"existing"`` when nothing was built) and a note (empty
        unless the native build fell back to the Python one).
    """
    fmu_dir = Path(fmu_dir)
    if all(is_fresh(fmu_dir, n, binary) for n in names):
        return fmu_dir, "existing", ""
    # the digests are taken before the build: a source edited while it runs leaves the FMU stale
    note = ""
    if binary != "native":
        digests = {n: build.sources_digest(n, binary) for n in names}
        build.build_fmus(fmu_dir, names=names, binary=binary)
        built = binary
    else:
        try:
            digests = {n: build.sources_digest(n, "native") for n in names}
            build.build_fmus(fmu_dir, names=names, binary="native", platforms="host")
            built = "native"
        except Exception as exc:  # noqa: BLE001 - no C compiler: the Python build still runs here
            digests = {n: build.sources_digest(n, "pythonfmu") for n in names}
            build.build_fmus(fmu_dir, names=names, binary="pythonfmu")
            built = "pythonfmu"
            note = f"(native build unavailable: {exc}; using the Python FMUs)"
    for n in names:
        _write_stamp(fmu_dir, n, built, digests[n])
    return fmu_dir, built, note


def adopt_fmus(build_dir, fmu_dir, names, binary: str = "native") -> Path:
    """Copy ``build_dir/NAME.fmu`` into ``fmu_dir`` and stamp each as built from the installed sources.

    For a ``build_dir`` that :func:`fogcompass.fmu.build.build_fmus` made from the installed sources in
    this run, for the host (as :func:`ensure_fmus` builds): the test suite builds the FMUs once per session
    and hands them to the scenario runs this way instead of building them again in every run's folder.
    Each file is copied to a temporary name and renamed into place, the stamp written after it.

    Returns
    -------
    Path
        ``fmu_dir``.
    """
    import os
    import shutil
    import tempfile

    if binary not in _SERVES:
        raise ValueError(f"binary must be one of {', '.join(_SERVES)}, got {binary!r}")
    src, dst = Path(build_dir), Path(fmu_dir)
    dst.mkdir(parents=True, exist_ok=True)
    for n in names:
        fd, tmp = tempfile.mkstemp(prefix=f".{n}-", suffix=".fmu.part", dir=dst)
        os.close(fd)
        make_like_a_plain_write(tmp)
        try:
            shutil.copyfile(src / f"{n}.fmu", tmp)
            os.replace(tmp, dst / f"{n}.fmu")
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        _write_stamp(dst, n, binary, build.sources_digest(n, binary))
    return dst
