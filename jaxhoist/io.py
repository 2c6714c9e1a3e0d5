"""Safe output: validate every output before any work (`check_outputs`, `prepare_output_dir`, from
`jaxhoist.outputs`, re-exported here), then write each through one atomic writer (`write_atomic`): an
exclusively created temporary file (random name, ``O_EXCL``, never through a symbolic link) in the destination
directory, placed by ``os.link`` (fails if the name exists: racing writers never replace each other) or, with
``overwrite``, ``os.replace`` (a symbolic link at the destination is replaced, not followed). Modes follow the
umask; errors, SIGTERM and SIGINT leave no temporary file. Every error is one line naming the path (and the
option) and a ``ValueError`` or ``OSError`` subclass.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io as stdio
import json
import math
import os
import signal
import tempfile
import threading
import zipfile
import zlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from .outputs import (
    OutputError,
    OutputExistsError,
    PathLike,
    check_outputs,
    check_writable,
    exists_error,
    make_output_dir,
    prepare_output_dir,
    stat_or_none,
    validate_output,
)

__all__ = [
    "CorruptOutputError",
    "OutputError",
    "OutputExistsError",
    "check_outputs",
    "check_writable",
    "figure_format",
    "load_npz_meta",
    "make_output_dir",
    "prepare_output_dir",
    "save_csv",
    "save_figure",
    "save_json",
    "save_npz",
    "save_text",
    "write_atomic",
]
_NO_HARDLINKS = {errno.EPERM, errno.EXDEV, errno.ENOTSUP, errno.EOPNOTSUPP, errno.ENOSYS}
_SIGNALS = tuple(getattr(signal, n) for n in ("SIGTERM", "SIGINT", "SIGHUP") if hasattr(signal, n))
_UMASK_LOCK = threading.Lock()


class CorruptOutputError(ValueError):
    """A file is not a readable jaxhoist output (not an ``.npz``, truncated, no or bad ``meta``)."""


def _umask() -> int:
    """The process umask, read without changing it where the platform allows."""
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            return next(int(line.split()[1], 8) for line in fh if line.startswith("Umask:"))
    except (OSError, ValueError, IndexError, StopIteration):
        with _UMASK_LOCK:  # fallback: set and restore at once
            mask = os.umask(0o077)
            os.umask(mask)
        return mask


def _remove(path: str | None) -> None:
    with contextlib.suppress(OSError, TypeError):  # TypeError: None, no file yet
        os.unlink(path)  # type: ignore[arg-type]


def _guard_signals(state: dict) -> Callable[[], None]:
    """While writing, SIGTERM/SIGINT/SIGHUP remove the temporary file, then act as before. Returns the undo."""
    previous: dict[int, Any] = {}

    def handler(signum, frame):
        prev = previous[signum]
        if getattr(prev, "_jaxhoist_cleanup", False) or not callable(prev):
            _remove(state["tmp"])
        if callable(prev):  # e.g. KeyboardInterrupt: write_atomic removes the file as the exception passes
            return prev(signum, frame)
        signal.signal(signum, signal.SIG_DFL)  # die by the same signal
        os.kill(os.getpid(), signum)
        raise SystemExit(128 + signum)

    handler.__dict__["_jaxhoist_cleanup"] = True
    if threading.current_thread() is threading.main_thread():  # handlers can only be set there
        for sig in _SIGNALS:
            if (prev := signal.getsignal(sig)) is not None and prev != signal.SIG_IGN:
                previous[sig] = prev
                signal.signal(sig, handler)

    def restore() -> None:
        for sig, prev in previous.items():
            signal.signal(sig, prev)

    return restore


def _place(tmp: str, dest: Path, overwrite: bool) -> None:
    if overwrite:
        return os.replace(tmp, dest)  # a symbolic link at dest is replaced, not followed
    try:
        os.link(tmp, dest)  # atomic; FileExistsError if the name exists, whatever it is
        return _remove(tmp)
    except FileExistsError:
        raise exists_error("", str(dest)) from None
    except OSError as e:
        if e.errno not in _NO_HARDLINKS:
            raise
    try:  # no hard links here: reserve the name exclusively, then replace the reservation atomically
        fd = os.open(dest, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o600)
    except FileExistsError:
        raise exists_error("", str(dest)) from None
    mine = os.fstat(fd)
    os.close(fd)
    try:
        os.replace(tmp, dest)
    except BaseException:
        now = stat_or_none(dest, follow=False)
        if now is not None and (now.st_dev, now.st_ino) == (mine.st_dev, mine.st_ino):
            _remove(str(dest))
        raise


def write_atomic(path: PathLike, write: Callable[[BinaryIO], object], overwrite: bool = False) -> Path:
    """Write a file atomically: ``write(fh)`` fills a temporary file, which is then put in place.

    Args:
        path: the output file.
        write: called with the temporary file opened for binary writing.
        overwrite: whether an existing file (or a symbolic link, which is replaced, not followed) may be replaced.

    Returns:
        ``path`` as a ``Path``.

    Raises:
        OutputExistsError: the file exists (or another writer placed it meanwhile) and ``overwrite`` is false.
        OutputError: writing failed (e.g. ``No space left on device``). ValueError, OSError: an invalid path (see
            `check_outputs`). Other exceptions from ``write`` propagate; no temporary file is left.
    """
    dest = validate_output(None, path, overwrite, probe=False)
    state: dict[str, str | None] = {"tmp": None}
    restore = _guard_signals(state)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{dest.name[:100]}.", suffix=".tmp", dir=dest.parent)
        state["tmp"] = tmp
        try:
            os.fchmod(fd, 0o666 & ~_umask())  # as open() would; mkstemp makes 0o600
            with os.fdopen(fd, "wb") as fh:
                write(fh)
                fh.flush()
                os.fsync(fh.fileno())
            _place(tmp, dest, overwrite)
            state["tmp"] = None
        except BaseException:
            _remove(tmp)
            raise
    except (OutputExistsError, OutputError):
        raise
    except OSError as e:
        err = OutputError(f"cannot write {str(dest)!r}: {e.strerror or e}")
        err.errno = e.errno
        raise err from e
    finally:
        restore()
    return dest


def _jsonable(obj: Any, where: str = "", finite: bool = True) -> Any:
    """``obj`` with NumPy scalars and arrays as Python values; non-finite floats raise when ``finite``."""
    if isinstance(obj, dict):
        return {
            (k.item() if isinstance(k, np.generic) else k): _jsonable(v, f"{where}[{k!r}]", finite)
            for k, v in obj.items()
        }
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v, f"{where}[{i}]", finite) for i, v in enumerate(obj)]
    if isinstance(obj, (np.ndarray, np.generic)):
        return _jsonable(obj.tolist(), where, finite)
    if isinstance(obj, float) and finite and not math.isfinite(obj):
        raise ValueError(f"{obj!r} at {where or 'the top level'} is not valid JSON")
    return obj


def save_text(path: PathLike, text: str, overwrite: bool = False) -> Path:
    """Write ``text`` (UTF-8) with `write_atomic` (same arguments, return value and errors)."""
    data = text.encode("utf-8")
    return write_atomic(path, lambda fh: fh.write(data), overwrite)


def save_json(path: PathLike, obj: Any, overwrite: bool = False) -> Path:
    """Write ``obj`` as JSON (indent 2; NumPy scalars and arrays converted) with `write_atomic`.

    Raises:
        ValueError: ``obj`` holds NaN or infinity (not JSON) or a value JSON cannot represent; and as
            `write_atomic`.
    """
    try:
        text = json.dumps(_jsonable(obj), indent=2, allow_nan=False) + "\n"
    except (ValueError, TypeError) as e:
        raise ValueError(f"cannot write {os.fspath(path)!r}: {e}") from e
    return save_text(path, text, overwrite)


def save_csv(path: PathLike, header: Sequence[str], columns: Any, overwrite: bool = False) -> Path:
    """Write equal-length columns as CSV (a header row, floats in round-trip precision) with `write_atomic`.

    Args:
        header: one name per column.
        columns: 2-D array-like, one entry per column: shape ``(len(header), n_rows)``.

    Raises:
        ValueError: columns do not match the header or are not 1-D of one length; and as `write_atomic`.
    """
    cols = [np.asarray(c) for c in columns]
    if not cols or len(cols) != len(header) or any(c.ndim != 1 or len(c) != len(cols[0]) for c in cols):
        raise ValueError(
            f"cannot write {os.fspath(path)!r}: need {len(header)} 1-D columns of one length "
            f"(got shapes {[c.shape for c in cols]})"
        )
    buf = stdio.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(header)
    out.writerows([repr(x) if isinstance(x, float) else x for x in row] for row in zip(*(c.tolist() for c in cols)))
    return save_text(path, buf.getvalue(), overwrite)


def figure_format(path: PathLike, fig: Any = None) -> str:
    """The Matplotlib format named by ``path``'s suffix (e.g. ``"png"``); call it early to validate an option.

    Raises:
        ValueError: no suffix, or a format Matplotlib (``fig``'s canvas, or the default one) cannot write.
    """
    from matplotlib.backend_bases import FigureCanvasBase

    fmt = Path(os.fspath(path)).suffix[1:].lower()
    supported = (fig.canvas if fig is not None else FigureCanvasBase).get_supported_filetypes()
    if fmt not in supported:
        raise ValueError(
            f"{os.fspath(path)!r}: figure format {fmt or '(no suffix)'!r} is not one of {', '.join(sorted(supported))}"
        )
    return fmt


def save_figure(path: PathLike, fig: Any, overwrite: bool = False, dpi: float = 110) -> Path:
    """Save a Matplotlib figure, in the format named by the suffix, with `write_atomic`.

    Raises:
        ValueError: unknown format (see `figure_format`); and as `write_atomic`.
    """
    fmt = figure_format(path, fig)
    return write_atomic(path, lambda fh: fig.savefig(fh, format=fmt, dpi=dpi), overwrite)


def save_npz(path: PathLike, arrays: Mapping[str, Any], meta: Mapping[str, Any], overwrite: bool = False) -> Path:
    """Write ``arrays`` and ``meta`` (JSON under the key ``meta``) to an ``.npz`` file with `write_atomic`.

    Args:
        arrays: name -> numeric array (object arrays are refused: loading them would need pickle).
        meta: JSON-serialisable metadata (NumPy values converted), read back by `load_npz_meta`.

    Raises:
        ValueError: an array is named ``meta`` or holds objects, or ``meta`` is not serialisable; and as
            `write_atomic`.
    """
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    if bad := [k for k, v in payload.items() if k == "meta" or v.dtype == object]:
        raise ValueError(f"cannot write {os.fspath(path)!r}: arrays {bad} are named 'meta' or hold Python objects")
    try:
        payload["meta"] = np.asarray(json.dumps(_jsonable(dict(meta), finite=False), sort_keys=True))
    except (ValueError, TypeError) as e:
        raise ValueError(f"cannot write {os.fspath(path)!r}: meta: {e}") from e
    return write_atomic(path, lambda fh: np.savez(fh, **payload), overwrite)  # type: ignore[arg-type]


def load_npz_meta(path: PathLike) -> dict:
    """The metadata (``meta`` entry, a JSON object) of an ``.npz`` output file, loaded without pickle.

    Raises:
        FileNotFoundError: no such file. IsADirectoryError: a directory. PermissionError: unreadable.
        CorruptOutputError: not an ``.npz``, truncated, no ``meta`` entry, or ``meta`` not a JSON object.
    """
    text = os.fsdecode(os.fspath(path))

    def bad(why: str, e: BaseException | None = None) -> CorruptOutputError:
        cause = f" ({(str(e).strip().splitlines() or [type(e).__name__])[0]})" if e is not None else ""
        return CorruptOutputError(f"{text!r} {why}{cause}")

    if os.path.isdir(text):
        raise IsADirectoryError(f"{text!r} is a directory, not a jaxhoist output file")
    try:
        fh = open(text, "rb")  # closed by the with-block below
    except FileNotFoundError:
        raise FileNotFoundError(f"output file {text!r} does not exist") from None
    except OSError as e:
        raise type(e)(f"cannot read {text!r}: {e.strerror or e}") from e
    unreadable = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)
    with fh:
        try:
            data = np.load(fh, allow_pickle=False)
        except unreadable as e:
            raise bad("is not a readable .npz archive", e) from e
        if not hasattr(data, "files"):
            raise bad("is a single .npy array, not an .npz archive")
        if "meta" not in data.files:
            raise bad("has no 'meta' entry: it was not written by jaxhoist")
        try:
            raw = data["meta"]
        except unreadable as e:
            raise bad("has an unreadable 'meta' entry", e) from e
    if raw.ndim != 0 or raw.dtype.kind != "U":
        raise bad("has a 'meta' entry that is not a JSON string")
    try:
        meta = json.loads(str(raw))
    except (ValueError, RecursionError) as e:
        raise bad("has a 'meta' entry that is not valid JSON", e) from e
    if not isinstance(meta, dict):
        raise bad(f"has a 'meta' entry that is a JSON {type(meta).__name__}, not an object")
    return meta
