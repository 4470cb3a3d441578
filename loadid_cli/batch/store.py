"""The results of a batch on disk: one JSON file per log, keyed by content and settings.

Each result is written atomically as soon as its task completes, so a batch that is killed
keeps every finished log, and a rerun skips them (``--force`` redoes them). The key is the log's
content hash and the settings' hash: a renamed or moved log is not estimated again, an edited
one or a changed option is.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from .._atomic import write_text_atomic
from ..errors import DataFormatError
from .jobs import LogJob, LogResult

__all__ = ["ResultStore"]

_RUNS = "runs"


class ResultStore:
    """The ``runs/`` folder of a batch output.

    Parameters
    ----------
    root : Path
        The batch's output folder (``fleet/``).
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.runs = self.root / _RUNS

    def _path(self, job: LogJob) -> Path:
        return self.runs / f"{job.key}.json"

    def has(self, job: LogJob) -> bool:
        return self._path(job).is_file()

    def get(self, job: LogJob) -> LogResult:
        """The stored result of ``job``, under its current path and robot name.

        Raises
        ------
        DataFormatError
            When the stored file is not a result (damaged, or written by something else).
        """
        path = self._path(job)
        try:
            stored = LogResult.from_dict(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise DataFormatError(f"{path}: not a loadid batch result ({err}); remove it or "
                                  "rerun with --force") from err
        # The content is the same; the file may have moved or been renamed since.
        return replace(stored, job=replace(stored.job, path=job.path, robot=job.robot,
                                           mapping=job.mapping))

    def put(self, result: LogResult) -> None:
        """Write one result atomically."""
        write_text_atomic(self._path(result.job),
                          json.dumps(result.to_dict(), allow_nan=False) + "\n")

    def split(self, jobs: list[LogJob], force: bool = False
              ) -> tuple[list[LogJob], list[LogResult]]:
        """The jobs still to run, and the stored results of the others."""
        todo: list[LogJob] = []
        done: list[LogResult] = []
        for job in jobs:
            if not force and self.has(job):
                done.append(self.get(job))
            else:
                todo.append(job)
        return todo, done
