"""Reading and writing the files of a run dir, atomically."""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any


def atomic_write(path: str | Path, write: Any, mode: str = "w") -> Path:
    """Write a file through a temporary file in the same folder, flush it to disk, then rename
    it into place: a reader never sees a half-written file, and a failed or interrupted write
    leaves the old file (or none) and no temporary file.

    :param path: destination; missing parent folders are created
    :param write: ``write(fileobj)`` produces the content, or a str / bytes to write as is
    :param mode: ``"w"`` (text: UTF-8, newlines written as given) or ``"wb"`` (binary)
    :return: the path
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode: expected 'w' (text) or 'wb' (binary), got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **({} if mode == "wb" else {"encoding": "utf-8", "newline": ""})) as f:
            if callable(write):
                write(f)
            else:
                f.write(write)
            f.flush()
            os.fsync(f.fileno())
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


def split_monitor(text: str, path: str | Path, strict: bool = True) -> tuple[dict[str, Any], str]:
    """Split the text of a ``monitor.csv`` into the JSON metadata of its ``#`` first line and the CSV after it.

    The one parser of the metadata line; :func:`read_monitor` and
    :func:`gbsrl_sb3.plotting.read_monitor` read the CSV part their own way.

    :param text: the whole file
    :param path: the file, for messages
    :param strict: a missing or unreadable metadata line is a ``ValueError``; when False, a
        missing line gives empty metadata, an unreadable one is dropped with a warning
    :return: the metadata (a mapping) and the CSV text (header, then one row per episode)
    """
    first, _, rest = text.partition("\n")
    if not first.startswith("#"):
        if strict:
            raise ValueError(f"{path}: the first line should be '#' followed by JSON metadata")
        return {}, text
    try:
        meta = json.loads(first[1:])
    except json.JSONDecodeError as err:
        meta, reason = None, f"not JSON ({err})"
    else:
        reason = f"JSON {type(meta).__name__}, not an object"
    if not isinstance(meta, dict):
        if strict:
            raise ValueError(f"{path}: the first line should be '#' followed by JSON metadata; it is {reason}")
        warnings.warn(f"{path}: first line is a comment but not JSON metadata; ignoring it")
        meta = {}
    return meta, rest


def read_monitor(path: str | Path) -> tuple[dict, list[dict]]:
    """Read a ``monitor.csv`` written by :class:`gbsrl_sb3.monitor.WorldMonitor`.

    :param path: the file
    :return: the JSON metadata of its first line and the rows as dicts of strings
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no monitor file (was the run started with `gbsrl train`?)")
    with path.open(newline="") as f:
        meta, text = split_monitor(f.read(), path)
    return meta, list(csv.DictReader(io.StringIO(text, newline="")))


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
