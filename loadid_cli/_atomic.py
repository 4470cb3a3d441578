"""Safe file output: never replace an input, check before the long work, write atomically.

An output is written to a temporary name in its own folder and renamed onto the target, so a
reader never sees a half-written file and a failed write leaves nothing behind. Before any work
starts, :func:`check_output` refuses an output that would replace an input (also through ``..``,
a symbolic or a hard link, or a file inside an input folder), an existing read-only file, and a
path whose folder cannot be written. Every failure is an :class:`~loadid_cli.errors.OutputError`
whose message names the path and the reason.
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import OutputError

__all__ = [
    "atomic_path",
    "write_text_atomic",
    "write_bytes_atomic",
    "ensure_not_input",
    "ensure_distinct",
    "check_output",
    "check_outputs",
]

PathLike = str | os.PathLike[str]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _reason(err: OSError, path: Path | None = None) -> str:
    if err.errno == errno.ENOSPC:
        return "no space left on the device"
    if path is not None:
        for parent in path.parents:
            if parent.exists():
                if not parent.is_dir():
                    return f"{parent} is a file, not a folder"
                break
    return err.strerror or str(err)


def _same(a: Path, b: Path) -> bool:
    """Whether two paths are one file: the same resolved name, or a hard link to it."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet): not the same file
        return False


def _inside(path: Path, folder: Path) -> bool:
    real, top = os.path.realpath(path), os.path.realpath(folder)
    try:
        return os.path.commonpath([real, top]) == top and real != top
    except ValueError:  # different drives
        return False


def ensure_not_input(
    output: PathLike, inputs: Iterable[PathLike | None], *, folder: bool = False
) -> None:
    """Refuse an output that would replace or write into an input.

    Parameters
    ----------
    output : path
        The file (or, with ``folder``, the folder) that a command is about to write.
    inputs : iterable of paths
        The files and folders that the command reads (``None`` entries are skipped).
    folder : bool
        ``output`` is a folder that the command fills and may replace; then an input inside
        it is refused too.

    Raises
    ------
    OutputError
        When ``output`` resolves (``os.path.realpath`` or ``os.path.samefile``) to an input,
        lies inside an input folder, or (``folder``) contains an input.
    """
    out = Path(output)
    for item in inputs:
        if item is None:
            continue
        src = Path(item)
        if _same(out, src):
            raise OutputError(f"{output}: is the input {item}; refusing to replace it "
                              "(choose another output path)")
        if src.is_dir() and _inside(out, src):
            raise OutputError(f"{output}: lies inside the input folder {item}; refusing to "
                              "write there (choose another output path)")
        if folder and _inside(src, out):
            raise OutputError(f"{output}: holds the input {item}; refusing to replace that "
                              "folder (choose another output folder)")


def ensure_distinct(outputs: Iterable[PathLike | None]) -> None:
    """Refuse two outputs of one command that are the same file."""
    seen: list[Path] = []
    for item in outputs:
        if item is None:
            continue
        p = Path(item)
        for q in seen:
            if _same(p, q):
                same = "" if str(q) == str(item) else f" (also as {q})"
                raise OutputError(f"{item}: given for two outputs{same}; each output needs "
                                  "its own path")
        seen.append(p)


def _check_writable(output: Path, *, folder: bool) -> None:
    """The early part of the checks that :func:`atomic_path` repeats at write time."""
    if output.exists():
        if output.is_dir() and not folder:
            raise OutputError(f"{output}: is a folder; expected a file name")
        if folder and not output.is_dir():
            raise OutputError(f"{output}: is a file; expected a folder")
        if not folder:
            _check_not_read_only(output)
    parent = output.parent
    ancestor = parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputError(f"{output}: cannot write ({ancestor} is a file, not a folder)")
    if ancestor != parent:
        if not os.access(ancestor, os.W_OK | os.X_OK):
            raise OutputError(f"{output}: cannot create its folder ({ancestor}: permission "
                              "denied)")
        return
    # the folder exists: try what the atomic write will do (a temporary file beside it)
    try:
        fd, name = tempfile.mkstemp(prefix=f".{output.name}.", suffix=".probe", dir=parent)
    except OSError as err:
        raise OutputError(f"{output}: cannot write (cannot create a file in {parent}: "
                          f"{_reason(err)})") from err
    os.close(fd)
    os.unlink(name)


def _check_not_read_only(path: Path) -> None:
    try:
        mode = path.stat().st_mode
    except OSError:
        return
    # the mode bits, not os.access: root may write anything, but a read-only file is the
    # user's statement that it must not be replaced
    if not mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH) or not os.access(path, os.W_OK):
        raise OutputError(f"{path}: is read-only; not replaced (make it writable or choose "
                          "another output path)")


def check_output(
    output: PathLike | None, inputs: Iterable[PathLike | None] = (), *, folder: bool = False
) -> None:
    """Check an output path before the work starts.

    It must not be an input (:func:`ensure_not_input`), not an existing read-only file, not a
    folder (or, with ``folder``, not a file), and its folder must be writable (a temporary file
    is created and removed there). ``None`` is accepted (no output).

    Raises
    ------
    OutputError
        Naming the path and the reason.
    """
    if output is None:
        return
    ensure_not_input(output, list(inputs), folder=folder)
    _check_writable(Path(output), folder=folder)


def check_outputs(
    outputs: Iterable[PathLike | None], inputs: Iterable[PathLike | None] = ()
) -> None:
    """:func:`check_output` for each file output, and :func:`ensure_distinct` over them."""
    outs = [o for o in outputs if o is not None]
    ins = list(inputs)
    for out in outs:
        check_output(out, ins)
    ensure_distinct(outs)


@contextmanager
def atomic_path(path: PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds.

    The file gets the permissions of a normally created one (0666 less the umask), not the
    0600 of :func:`tempfile.mkstemp`. An existing read-only ``path`` is not replaced.

    Raises
    ------
    OutputError
        When ``path`` is read-only, or creating, writing (an ``OSError`` inside the block) or
        renaming fails; the message names ``path`` and the reason.
    """
    path = Path(path)
    _check_not_read_only(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{path}: cannot write ({_reason(err, path)})") from err
    try:
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        raise OutputError(f"{path}: cannot write (cannot create a file in {path.parent}: "
                          f"{_reason(err)})") from err
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{path}: cannot write ({_reason(err)})") from err
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(path: PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes_atomic(path: PathLike, parts: Iterable) -> None:
    """Write the bytes-like ``parts`` (bytes, memoryviews, uint8 arrays), one after the other,
    to ``path`` atomically (see :func:`atomic_path`): a long table's pieces without joining
    them into one more copy."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        for part in parts:
            fh.write(part)
