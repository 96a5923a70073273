"""Writing outputs so that a failure or a cancel never leaves a half-written file, or half of a run's files."""
from __future__ import annotations

import contextlib
import os
import tempfile
from typing import List, Optional, Tuple

from ..errors import RoofReconError

# GDAL keeps statistics and overviews beside a raster; once the raster is replaced they describe the old one.
GDAL_SIDECARS = (".aux.xml", ".ovr")


def output_folder_problem(path: str) -> Optional[str]:
    """Why `path` cannot be written (its folder is missing, not a folder or refuses new files), or None."""
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        return f"{path} is a folder, not a file name"
    if not os.path.isdir(folder):
        return f"the output folder {folder} does not exist"
    try:  # a real attempt: permission bits say nothing for root or on a read-only mount
        fd, probe = tempfile.mkstemp(prefix=".roofrecon-probe.", dir=folder)
    except OSError as exc:
        return f"cannot write in the output folder {folder}: {exc.strerror or exc}"
    os.close(fd)
    os.unlink(probe)
    return None


def _hidden_temp(path: str) -> str:
    """A new, unused hidden path beside `path`, ending like it (so writers pick the same format)."""
    folder = os.path.dirname(os.path.abspath(path))
    try:  # core writers make their folder (a scene's, a report's); algorithms refuse a missing one up front
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise RoofReconError(f"Cannot create the output folder {folder}: {exc.strerror or exc}") from exc
    problem = output_folder_problem(path)
    if problem:
        raise RoofReconError(f"Cannot write {os.path.basename(path)}: {problem}")
    base, ext = os.path.splitext(os.path.basename(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=f".part{ext}", dir=folder)
    os.close(fd)
    os.unlink(tmp)
    return tmp


def replace_file(tmp: str, path: str) -> None:
    """Move `tmp` onto `path`, dropping the old file's GDAL sidecars."""
    os.replace(tmp, path)
    for sidecar in GDAL_SIDECARS:
        if os.path.exists(path + sidecar):
            os.unlink(path + sidecar)


def _remove(path: str) -> None:
    if os.path.isdir(path):
        return
    if os.path.lexists(path):
        os.unlink(path)


@contextlib.contextmanager
def atomic_output(path: str):
    """Yield a temporary path beside `path`; move it into place only if the block succeeds."""
    tmp = _hidden_temp(path)
    try:
        yield tmp
        replace_file(tmp, path)
    finally:
        _remove(tmp)


class OutputSet:
    """The outputs of one run: files are written under hidden names beside their targets and moved into
    place together by commit(); discard() removes them, and the files created in place (QGIS's vector
    sinks) that did not exist before the run."""

    def __init__(self):
        self._staged: List[Tuple[str, str]] = []
        self._created: List[str] = []
        self._backups: List[Tuple[str, str]] = []  # (hidden copy, path) of files replaced in place

    def stage(self, path: str) -> str:
        """The hidden path to write `path`'s content to."""
        tmp = _hidden_temp(path)
        self._staged.append((tmp, path))
        return tmp

    def created_in_place(self, path: str) -> None:
        """Note a file about to be (re)created whole at `path` by someone else: removed by discard(), and an
        old file there is kept aside until commit() (put back by discard())."""
        if not path:
            return
        if os.path.isfile(path):
            backup = _hidden_temp(path)
            os.replace(path, backup)
            self._backups.append((backup, path))
        self._created.append(path)

    def commit(self) -> None:
        for tmp, path in self._staged:
            replace_file(tmp, path)
        for backup, _ in self._backups:
            _remove(backup)
        self._staged, self._created, self._backups = [], [], []

    def discard(self) -> List[str]:
        """Remove everything written so far; returns the targets that had been started."""
        started = []
        for tmp, path in self._staged:
            if os.path.exists(tmp):
                started.append(path)
            _remove(tmp)
        for path in self._created:
            if os.path.exists(path):
                started.append(path)
            for suffix in ("", "-wal", "-shm", "-journal"):  # SQLite's companions of a GeoPackage
                _remove(path + suffix)
        for backup, path in self._backups:
            os.replace(backup, path)
        self._staged, self._created, self._backups = [], [], []
        return started


@contextlib.contextmanager
def all_or_nothing():
    """An OutputSet committed when the block succeeds and discarded when it raises (a cancel too)."""
    outputs = OutputSet()
    try:
        yield outputs
    except BaseException:
        outputs.discard()
        raise
    outputs.commit()
