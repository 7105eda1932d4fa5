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
           "replace_folder", "make_folder_like_a_plain_mkdir", "PART_SUFFIX"]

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


def make_folder_like_a_plain_mkdir(path) -> None:
    """Give a folder made by ``tempfile.mkdtemp`` (mode 0700) the mode a plain ``mkdir`` would (0777 less the
    umask), its sub-folders too."""
    mode = 0o777 & ~_umask()
    os.chmod(path, mode)
    for sub in Path(path).rglob("*"):
        if sub.is_dir() and not sub.is_symlink():
            os.chmod(sub, mode)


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


#: renameat2's flag that swaps two paths in one step (Linux >= 3.15)
_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths of one filesystem in one atomic step (Linux renameat2); False where that is not available."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd = -100
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False  # the kernel or the filesystem cannot swap
    raise OSError(err, os.strerror(err), str(b))


def replace_folder(staging, target) -> None:
    """Publish the finished folder ``staging`` as ``target`` (both in one filesystem, e.g. siblings).

    A missing or empty target: one rename.  An existing one is swapped with the new folder in one step (Linux), or
    else renamed aside, the new one renamed in and the old one removed (a process killed between those two renames
    leaves the old folder as ``.NAME.old-XXXX`` beside it).  Either way a reader sees the old folder or the new
    one, never a mix, and the old content is removed only once the new one is in place.  The caller decides
    whether an existing target may be replaced at all.
    """
    import shutil

    staging, target = Path(staging), Path(target)
    if target.is_symlink() or (target.exists() and not target.is_dir()):
        raise NotADirectoryError(errno.ENOTDIR, "is not a folder to replace", str(target))
    if target.is_dir() and not any(target.iterdir()):
        target.rmdir()
    if not target.exists():
        os.rename(staging, target)
        return
    if _exchange(staging, target):
        shutil.rmtree(staging, ignore_errors=True)  # now the old content
        return
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
    old.rmdir()
    os.rename(target, old)
    try:
        os.rename(staging, target)
    except BaseException:
        os.rename(old, target)
        raise
    shutil.rmtree(old, ignore_errors=True)
