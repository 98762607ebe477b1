"""Reading and writing the files of a run dir, atomically."""

from __future__ import annotations

import csv
import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any


def atomic_write(path: str | Path, write: Any, mode: str = "w") -> Path:
    """Write a file through a temporary file in the same folder, then rename it into place:
    a reader never sees a half-written file, and an interrupted write leaves the old one.

    :param path: destination
    :param write: ``write(fileobj)`` produces the content, or a str / bytes to write as is
    :param mode: ``"w"`` (text) or ``"wb"``
    :return: the path
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"newline": ""})) as f:
            if callable(write):
                write(f)
            else:
                f.write(write)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_csv(path: str | Path, rows: Iterable[dict], columns: Iterable[str]) -> Path:
    """Write dict rows as CSV, atomically.

    :param path: destination
    :param rows: one mapping per row
    :param columns: the header, in order
    :return: the path
    """
    rows, columns = list(rows), list(columns)

    def write(f: Any) -> None:
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)

    return atomic_write(path, write)


def read_monitor(path: str | Path) -> tuple[dict, list[dict]]:
    """Read a ``monitor.csv`` written by :class:`gbsrl_sb3.monitor.WorldMonitor`.

    :param path: the file
    :return: the JSON metadata of its first line and the rows as dicts of strings
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no monitor file (was the run started with `gbsrl train`?)")
    with path.open(newline="") as f:
        first = f.readline()
        if not first.startswith("#"):
            raise ValueError(f"{path}: the first line should be '#' followed by JSON metadata")
        meta = json.loads(first[1:])
        return meta, list(csv.DictReader(f))


def read_csv(path: str | Path) -> list[dict]:
    """Rows of a plain CSV file as dicts of strings.

    :param path: the file
    :return: its rows
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    with path.open(newline="") as f:
        return list(csv.DictReader(f))
