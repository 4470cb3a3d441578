"""Write a report folder safely: only over a report of its own, never missing, never an input.

A report folder holds a manifest, :data:`MANIFEST`, that lists the files the report wrote.
:func:`write_report` fills a folder that does not exist, an empty one, or one that holds such a
manifest, and then removes only the files listed there; a folder with anything else in it and
no manifest is refused (it may be a user's work).

How the replacement stays safe when the process is killed at any moment:

- A new folder is written whole under a temporary sibling name and renamed into place: it
  appears complete or not at all.
- An existing report is replaced file by file, each file by an atomic rename from the
  temporary sibling folder (``os.replace``). Before the first rename, the manifest is rewritten
  to list the old and the new files, so a later run still knows every file that belongs to
  the report. Every name therefore holds, at every moment, either its old or its new content;
  the folder itself is never renamed away, so it is never missing, and the files a user put
  beside the report are never touched. ``index.html`` is renamed last, so a reader who sees
  the new page sees the new figures. Only then are the old files that the new report no
  longer has removed, and the manifest lists the new files alone.

A killed run leaves the temporary sibling folder (``.NAME.*.new``) behind, never a damaged
report. Folders are not swapped with a symbolic link or ``renameat2(RENAME_EXCHANGE)``: the
first changes what the target is (a link, not a folder), the second is Linux-only.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path, PurePosixPath
from typing import Any

from .._atomic import check_output, write_text_atomic
from .._version import __version__
from ..errors import OutputError
from .build import Progress, Report

__all__ = ["MANIFEST", "check_report_folder", "write_report", "report_files"]

#: The manifest of a report folder: the files it wrote, relative to the folder.
MANIFEST = ".loadid-report.json"

#: ``printer(index_html, pdf)``: writes ``report.pdf`` from the page (see ``report.browser``).
PdfPrinter = Callable[[Path, Path], None]


def _relative(name: Any, manifest: Path) -> str:
    """A manifest entry, checked to name a file inside the folder."""
    if not isinstance(name, str) or not name:
        raise OutputError(f"{manifest}: entry {name!r} is not a file name; expected the "
                          "manifest that loadid report writes")
    p = PurePosixPath(name)
    if p.is_absolute() or ".." in p.parts or name == MANIFEST or "\\" in name:
        raise OutputError(f"{manifest}: entry {name!r} names a file outside the report; "
                          "refusing to remove it")
    return str(p)


def report_files(folder: str | os.PathLike[str]) -> list[str] | None:
    """The files that the report in ``folder`` wrote, or None when it holds no report.

    Raises
    ------
    OutputError
        When the manifest exists but is not one that ``loadid report`` writes.
    """
    manifest = Path(folder) / MANIFEST
    if not manifest.is_file():
        return None
    try:
        data = json.loads(manifest.read_text(encoding="utf-8"))
        files = data["files"]
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as err:
        raise OutputError(f"{manifest}: not a report manifest ({err}); expected the one that "
                          "loadid report writes") from err
    if not isinstance(files, list):
        raise OutputError(f"{manifest}: 'files' is not a list; expected the manifest that "
                          "loadid report writes")
    return [_relative(f, manifest) for f in files]


def _previous_files(out: Path) -> list[str]:
    """The files of the report that ``out`` holds ([] for a new or empty folder)."""
    if not out.exists():
        return []
    if not out.is_dir():
        raise OutputError(f"{out}: is a file; expected an output folder")
    files = report_files(out)
    if files is not None:
        return files
    if any(out.iterdir()):
        raise OutputError(f"{out}: folder is not empty and holds no report of loadid (no "
                          f"{MANIFEST}); expected a new, an empty or a previous report folder")
    return []


def check_report_folder(out_dir: str | os.PathLike[str],
                        inputs: Iterable[str | os.PathLike[str] | None] = ()) -> None:
    """Check an output folder before any work: what :func:`write_report` would refuse.

    Parameters
    ----------
    out_dir : path
    inputs : iterable of paths
        The files and folders the report reads (log, mapping, truth, baseline).

    Raises
    ------
    OutputError
        When ``out_dir`` is an input, lies inside an input folder or holds an input; is a file;
        is a non-empty folder without a report manifest; or cannot be written.
    """
    check_output(out_dir, inputs, folder=True)
    _previous_files(Path(out_dir))


def _write_manifest(folder: Path, files: Iterable[str]) -> None:
    text = json.dumps({"generator": "loadid report", "loadid_version": __version__,
                       "files": sorted(set(files))}, indent=1) + "\n"
    write_text_atomic(folder / MANIFEST, text)


def _stage(report: Report, folder: Path, progress: Progress | None) -> list[str]:
    """Write every file of the report into ``folder``; returns their names, page last."""
    (folder / "figures").mkdir()
    written: list[str] = []
    n = sum(len(f.files) for f in report.figures)
    for fig in report.figures:
        for name, data in fig.files.items():
            (folder / "figures" / name).write_bytes(data)
            written.append(f"figures/{name}")
            if progress is not None:
                progress("writing figures", len(written), n)
    (folder / "results.json").write_text(
        json.dumps(report.results, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    written.append("results.json")
    if report.urdf is not None:
        (folder / "payload.urdf.xml").write_text(report.urdf, encoding="utf-8")
        written.append("payload.urdf.xml")
    (folder / "index.html").write_text(report.html, encoding="utf-8")
    written.append("index.html")
    return written


def _order(name: str) -> tuple[int, str]:
    # the page last: whoever sees the new page finds the new figures and numbers
    return (2 if name == "index.html" else 1 if "/" not in name else 0, name)


def _replace_into(staging: Path, out: Path, files: list[str], previous: list[str]) -> None:
    """Move the staged files into an existing report folder, one atomic rename each."""
    _write_manifest(out, [*previous, *files])
    for name in sorted(files, key=_order):
        target = out / name
        target.parent.mkdir(parents=True, exist_ok=True)
        if target.is_dir() and not target.is_symlink():
            raise OutputError(f"{target}: is a folder; expected a file of the previous report")
        os.replace(staging / name, target)
    for name in sorted(set(previous) - set(files)):
        stale = out / name
        if stale.is_symlink() or stale.is_file():
            stale.unlink()
    figures = out / "figures"
    if figures.is_dir() and not any(figures.iterdir()):
        figures.rmdir()
    _write_manifest(out, files)


def write_report(report: Report, out_dir: str | os.PathLike[str],
                 progress: Progress | None = None, *,
                 pdf: PdfPrinter | None = None) -> list[Path]:
    """Write ``index.html``, ``figures/``, ``results.json``, ``payload.urdf.xml`` (and the PDF).

    Parameters
    ----------
    report : Report
    out_dir : path
        A new folder, an empty one, or a previous report (which is replaced; see the module's
        notes for how a kill at any moment leaves the old or the new report in place).
    progress : callable, optional
    pdf : callable, optional
        ``pdf(index_html, report_pdf)``, run on the staged page before it is moved into place.

    Returns
    -------
    list of Path
        The files written, relative to ``out_dir`` (the manifest aside).

    Raises
    ------
    OutputError
        When ``out_dir`` is not a report folder, or a write fails (the message names the path
        and the reason).
    """
    out = Path(out_dir)
    previous = _previous_files(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".new", dir=out.parent))
    except OSError as err:
        raise OutputError(f"{out}: cannot write ({err.strerror or err})") from err
    try:
        files = _stage(report, staging, progress)
        if pdf is not None:
            if progress is not None:
                progress("printing report.pdf", 0, 1)
            pdf(staging / "index.html", staging / "report.pdf")
            files.append("report.pdf")
        if out.exists():
            _replace_into(staging, out, files, previous)
        else:
            _write_manifest(staging, files)
            os.chmod(staging, 0o755)
            os.replace(staging, out)  # a new folder appears whole
    except OSError as err:
        raise OutputError(f"{out}: cannot write ({err.strerror or err})") from err
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return [Path(f) for f in files]
