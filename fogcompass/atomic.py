"""Files that appear whole or not at all.

Every file fogcompass writes goes through :func:`atomic_output` (or one of its shorthands): the
content is written to a temporary file in the target's folder (``.NAME.XXXXXXXX.part``), flushed
and fsynced, and renamed over the target only when the writer finished without an exception.  A
failed, interrupted (Ctrl-C) or killed run leaves the previous file as it was (a killed one may
leave a ``.part`` file beside it, never a cut target).  ``os.replace`` is atomic within one
filesystem, so two runs writing the same target at once both succeed and one of the two complete
files remains.  A symbolic link is followed (its target is replaced, the link stays); a character
device or a FIFO (``/dev/null``, ``/dev/stdout``, a pipe) is written through -- the node is never
replaced by a regular file, and ``/dev/full`` gives its ENOSPC error; a block device or a socket is
refused.

Examples
--------
>>> with atomic_output("out.csv") as fh:            # doctest: +SKIP
...     fh.write("time_s,x\\n")
>>> with atomic_path("figure.png") as tmp:          # doctest: +SKIP
...     fig.savefig(tmp)                             # any writer that takes a path
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
from pathlib import Path

__all__ = ["atomic_output", "atomic_path", "write_text", "write_bytes", "is_stream", "make_like_a_plain_write",
           "PART_SUFFIX"]

PART_SUFFIX = ".part"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: the permissions a plain ``open(path, "w")`` would give (mkstemp makes 0600 files)
_FILE_MODE = 0o666 & ~_umask()


def make_like_a_plain_write(path) -> None:
    """Give a file made by ``tempfile.mkstemp`` (mode 0600) the mode a plain ``open(path, "w")`` would (0666 less
    the umask), so that a published file is readable by whoever could read a normally written one."""
    os.chmod(path, _FILE_MODE)


def _check_target(path: Path) -> None:
    """Refuse a target that cannot be a file before anything is written: no name, a directory, or a folder part
    that is a file."""
    if not path.name or path.name in (".", ".."):
        raise IsADirectoryError(errno.EISDIR, "names a folder, not a file to write", str(path))
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a directory, not a file to write", str(path))
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise NotADirectoryError(errno.ENOTDIR, f"{parent} is a file, not a folder", str(path))
            break


def _temp_in(path: Path) -> Path:
    _check_target(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=PART_SUFFIX, dir=path.parent)
    os.close(fd)
    os.chmod(tmp, _FILE_MODE)
    return Path(tmp)


def _publish(tmp: Path, path: Path) -> None:
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


def _kind(path: Path) -> str:
    """'missing', 'file', 'stream' (a character device or a FIFO: written through) or 'other' (refused)."""
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):  # the target check names a folder part that is a file
        return "missing"
    if stat.S_ISREG(st.st_mode):
        return "file"
    if stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode):
        return "stream"
    if stat.S_ISDIR(st.st_mode):
        return "file"  # _check_target names it
    return "other"


def is_stream(path) -> bool:
    """Whether ``path`` (followed if a link) is a character device or a FIFO, which outputs are written through
    (and beside which no sidecar file is made)."""
    return _kind(Path(os.path.realpath(path))) == "stream"


@contextlib.contextmanager
def _through(path: Path, suffix: str | None):
    """A character device or FIFO (``/dev/null``, ``/dev/stdout``, a pipe): the content goes to a temporary file
    first, then is written into the node, which stays what it is (ENOSPC from ``/dev/full`` is an error)."""
    fd, name = tempfile.mkstemp(prefix=".fogcompass-", suffix=PART_SUFFIX + (suffix or ""))
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb") as src, open(path, "wb") as dst:
            while True:
                chunk = src.read(1 << 20)
                if not chunk:
                    break
                dst.write(chunk)
    finally:
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None):
    """A temporary path in ``path``'s folder, renamed to ``path`` if the block completes.

    ``suffix`` (e.g. ``".png"``) is appended to the temporary name for writers that pick the
    format from the extension.  A symbolic link is followed: its target is replaced (the link stays); a
    character device or a FIFO is written through, never replaced by a file; a block device or a socket is
    refused.
    """
    path = Path(path)
    if path.is_symlink():
        path = Path(os.path.realpath(path))
    kind = _kind(path)
    if kind == "other":
        raise IsADirectoryError(errno.EINVAL, "is a block device or a socket, not a file to write", str(path))
    if kind == "stream":
        with _through(path, suffix) as tmp:
            yield tmp
        return
    tmp = _temp_in(path)
    if suffix:
        named = tmp.with_name(tmp.name + suffix)
        os.replace(tmp, named)
        tmp = named
    try:
        yield tmp
        _publish(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_output(path, mode: str = "w", encoding: str | None = "utf-8", newline: str | None = None):
    """An open file whose content replaces ``path`` when the block completes (see the module docstring)."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp:
        kwargs = {} if "b" in mode else {"encoding": encoding, "newline": newline}
        with open(tmp, mode, **kwargs) as fh:
            yield fh


def write_text(path, text: str, encoding: str = "utf-8") -> Path:
    """``Path.write_text``, atomically."""
    with atomic_output(path, "w", encoding=encoding) as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path, data: bytes) -> Path:
    """``Path.write_bytes``, atomically."""
    with atomic_output(path, "wb") as fh:
        fh.write(data)
    return Path(path)
