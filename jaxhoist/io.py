"""Safe output: atomic writes that never overwrite a user's file by surprise."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np


class OutputExistsError(FileExistsError):
    """Raised when an output file exists and overwriting was not requested."""


def check_writable(path, overwrite: bool = False) -> Path:
    """Validate an output path before any work is done."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputExistsError(f"output file {str(path)!r} exists; pass --overwrite (overwrite=True) to replace it")
    if path.parent and not path.parent.exists():
        raise FileNotFoundError(f"output directory {str(path.parent)!r} does not exist")
    return path


def save_npz(path, arrays: dict, meta: dict, overwrite: bool = False) -> Path:
    """Write ``arrays`` and ``meta`` (stored as a JSON string under key ``meta``) to ``path``.

    Written to a temporary file in the same directory and renamed into place, so a crash
    never leaves a partial file.
    """
    path = check_writable(path, overwrite)
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    payload["meta"] = np.asarray(json.dumps(meta, sort_keys=True))
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **payload)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
