"""Atomic file writes: a reader never sees half a file (a leaf module: the envs use it too)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any


def atomic_write(path: str | Path, write: Any, mode: str = "w") -> Path:
    """Write a file through a temporary file in the same folder, flush it to disk, then rename
    it into place: a reader never sees a half-written file, and a failed or interrupted write
    leaves the old file (or none) and no temporary file. Temporary names are unique per call.

    :param path: destination; missing parent folders are created
    :param write: ``write(fileobj)`` produces the content, or a str / bytes to write as is
    :param mode: ``"w"`` (text: UTF-8, newlines written as given) or ``"wb"`` (binary)
    :return: the path
    :raises OSError: naming ``path`` when the write fails (a full disk, a file-size limit)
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
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        if err.filename is not None:
            raise
        raise OSError(err.errno, err.strerror or str(err), str(path)) from err  # a full disk: say which file
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
