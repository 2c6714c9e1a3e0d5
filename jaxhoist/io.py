"""Safe output: validate every output before any work (:func:`check_outputs`, :func:`prepare_output_dir`), then
write each through one atomic writer (:func:`write_atomic`): an exclusively created temporary file (random name,
``O_EXCL``, never through a symbolic link) in the destination directory, placed by ``os.link`` (fails if the name
exists: racing writers never replace each other) or, with ``overwrite``, ``os.replace`` (a symbolic link at the
destination is replaced, not followed). Modes follow the umask; errors, SIGTERM and SIGINT leave no temporary
file. Every error is one line naming the path (and the option) and a ``ValueError`` or ``OSError`` subclass.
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
import stat
import tempfile
import threading
import zipfile
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

PathLike = str | os.PathLike
_NO_HARDLINKS = {errno.EPERM, errno.EXDEV, errno.ENOTSUP, errno.EOPNOTSUPP, errno.ENOSYS}
_SIGNALS = tuple(getattr(signal, n) for n in ("SIGTERM", "SIGINT", "SIGHUP") if hasattr(signal, n))
_UMASK_LOCK = threading.Lock()


class OutputExistsError(FileExistsError):
    """An output file exists and overwriting was not requested (or another writer placed it first)."""


class OutputError(OSError):
    """Writing an output failed (full disk, I/O error, ...); the temporary file has been removed."""


class CorruptOutputError(ValueError):
    """A file is not a readable jaxhoist output (not an ``.npz``, truncated, no or bad ``meta``)."""


def _stat(path: PathLike, follow: bool = True) -> os.stat_result | None:
    try:
        return os.stat(path, follow_symlinks=follow)
    except (OSError, ValueError):
        return None


def _exists(pre: str, text: str) -> OutputExistsError:
    return OutputExistsError(f"{pre}output file {text!r} exists; pass --overwrite (overwrite=True) to replace it")


def _check_dir(pre: str, directory: Path, text: str, probe: bool = True) -> None:
    """Raise unless ``directory`` is an existing directory in which files can be created."""
    st = _stat(directory)
    if st is None:
        raise FileNotFoundError(f"{pre}directory {str(directory)!r} does not exist (for {text!r})")
    if not stat.S_ISDIR(st.st_mode):
        raise NotADirectoryError(f"{pre}{str(directory)!r} is not a directory (for {text!r})")
    why = None if os.access(directory, os.W_OK | os.X_OK) else "permission denied"
    if why is None and probe:  # os.access misses e.g. root on a read-only file system: really create a file
        try:
            fd, name = tempfile.mkstemp(prefix=".jaxhoist-probe.", suffix=".tmp", dir=directory)
            os.close(fd)
            os.unlink(name)
        except OSError as e:
            why = (e.strerror or str(e)).lower()
    if why is not None:
        raise PermissionError(f"{pre}cannot create files in {str(directory)!r} ({why}) for {text!r}")


def _validate(option: str | None, path: PathLike | None, overwrite: bool, probe: bool = True) -> Path:
    """Checks for one output file; see :func:`check_outputs`."""
    pre, text = f"{option}: " if option else "", os.fsdecode(os.fspath(path)) if path is not None else ""
    if not text:
        raise ValueError(f"{pre}the output path is empty")
    target, link = _stat(text), _stat(text, follow=False)
    if target is not None and stat.S_ISDIR(target.st_mode):
        raise IsADirectoryError(f"{pre}{text!r} is a directory; name an output file")
    if text.endswith(("/", os.sep)):
        raise ValueError(f"{pre}{text!r} ends with '/', which names a directory; name an output file")
    if link is not None and not overwrite:
        raise _exists(pre, text)
    if link is not None and not (stat.S_ISREG(link.st_mode) or stat.S_ISLNK(link.st_mode)):
        raise ValueError(f"{pre}{text!r} is not a regular file (device, FIFO, socket); not replacing it")
    _check_dir(pre, Path(text).parent, text, probe=probe)
    return Path(text)


def check_outputs(paths: Mapping[str, PathLike | None], overwrite: bool = False) -> dict[str, Path]:
    """Validate all output files of a command before any work is done.

    Args:
        paths: option name (e.g. ``"--out"``) -> output path; ``None`` entries (option not given) are skipped.
        overwrite: whether existing files may be replaced.

    Returns:
        option -> output path, for the options that were given.

    Raises:
        ValueError: two options name the same file (also through other spellings, hard or symbolic links), a
            path is empty, ends with '/' or (with overwrite) names something other than a regular file.
        IsADirectoryError: a path is a directory. FileNotFoundError: a parent directory does not exist
            (NotADirectoryError: it is not a directory). PermissionError: files cannot be created in it.
        OutputExistsError: a file exists and ``overwrite`` is false.
    """
    given = {option: p for option, p in paths.items() if p is not None}
    seen: dict[tuple, tuple[str, PathLike]] = {}
    for option, p in given.items():
        keys: set[tuple] = {("path", os.path.normcase(os.path.realpath(os.fspath(p))))}
        if (st := _stat(p)) is not None:
            keys.add(("inode", st.st_dev, st.st_ino))  # hard links and symbolic links to one file
        for key in keys:
            if key in seen:
                first, q = seen[key]
                raise ValueError(f"{first} and {option} name the same file ({os.fspath(q)!r} and {os.fspath(p)!r}); "
                                 "give each output its own path")
            seen[key] = (option, p)
    return {option: _validate(option, p, overwrite) for option, p in given.items()}


def check_writable(path: PathLike, overwrite: bool = False) -> Path:
    """Validate one output path: :func:`check_outputs` for a single file, with messages naming no option."""
    return _validate(None, path, overwrite)


def prepare_output_dir(path: PathLike, names: Iterable[str], overwrite: bool = False,
                       option: str = "--out") -> Path:
    """Validate a directory output (it may not exist yet) and its files; creates nothing (see make_output_dir).

    Args:
        path: the output directory.
        names: plain file names to be written in it.
        overwrite: whether existing files in it may be replaced.
        option: the option named in error messages.

    Returns:
        the directory as a ``Path`` (the files are ``directory / name``).

    Raises:
        NotADirectoryError: ``path`` is not a directory. FileNotFoundError: its parent does not exist (or it is a
            broken link). PermissionError: it (or its parent) is not writable. ValueError: a name is not a plain
            file name or repeats. OutputExistsError: a file exists and ``overwrite`` is false.
    """
    pre, text, names = f"{option}: ", os.fsdecode(os.fspath(path)), list(names)
    bad = [n for n in names if n in ("", ".", "..") or "/" in n or os.path.basename(n) != n]
    if not text or bad or len(set(names)) != len(names):
        raise ValueError(f"{pre}need a directory and distinct plain file names, got {text!r} and {names}")
    directory, st = Path(text), _stat(text)
    if st is None:
        if _stat(text, follow=False) is not None:
            raise FileNotFoundError(f"{pre}{text!r} is a broken symbolic link")
        _check_dir(pre, directory.parent, text)
        return directory
    if not stat.S_ISDIR(st.st_mode):
        raise NotADirectoryError(f"{pre}{text!r} exists and is not a directory")
    _check_dir(pre, directory, text)
    for name in names:
        _validate(option, directory / name, overwrite, probe=False)
    return directory


def make_output_dir(path: PathLike) -> Path:
    """Create (and return) an output directory validated by :func:`prepare_output_dir`; it may exist already.

    Raises:
        NotADirectoryError: a non-directory is in the way. OutputError: it cannot be created.
    """
    directory = Path(os.fspath(path))
    try:
        os.mkdir(directory)  # mode 0o777 & ~umask
    except FileExistsError:
        if not directory.is_dir():
            raise NotADirectoryError(f"{str(directory)!r} exists and is not a directory") from None
    except OSError as e:
        raise OutputError(f"cannot create directory {str(directory)!r}: {e.strerror or e}") from e
    return directory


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
        raise _exists("", str(dest)) from None
    except OSError as e:
        if e.errno not in _NO_HARDLINKS:
            raise
    try:  # no hard links here: reserve the name exclusively, then replace the reservation atomically
        fd = os.open(dest, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o600)
    except FileExistsError:
        raise _exists("", str(dest)) from None
    mine = os.fstat(fd)
    os.close(fd)
    try:
        os.replace(tmp, dest)
    except BaseException:
        if (now := _stat(dest, follow=False)) is not None and (now.st_dev, now.st_ino) == (mine.st_dev, mine.st_ino):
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
            :func:`check_outputs`). Other exceptions from ``write`` propagate; no temporary file is left.
    """
    dest = _validate(None, path, overwrite, probe=False)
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
        return {(k.item() if isinstance(k, np.generic) else k): _jsonable(v, f"{where}[{k!r}]", finite)
                for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v, f"{where}[{i}]", finite) for i, v in enumerate(obj)]
    if isinstance(obj, (np.ndarray, np.generic)):
        return _jsonable(obj.tolist(), where, finite)
    if isinstance(obj, float) and finite and not math.isfinite(obj):
        raise ValueError(f"{obj!r} at {where or 'the top level'} is not valid JSON")
    return obj


def save_text(path: PathLike, text: str, overwrite: bool = False) -> Path:
    """Write ``text`` (UTF-8) with :func:`write_atomic` (same arguments, return value and errors)."""
    data = text.encode("utf-8")
    return write_atomic(path, lambda fh: fh.write(data), overwrite)


def save_json(path: PathLike, obj: Any, overwrite: bool = False) -> Path:
    """Write ``obj`` as JSON (indent 2; NumPy scalars and arrays converted) with :func:`write_atomic`.

    Raises:
        ValueError: ``obj`` holds NaN or infinity (not JSON) or a value JSON cannot represent; and as
            :func:`write_atomic`.
    """
    try:
        text = json.dumps(_jsonable(obj), indent=2, allow_nan=False) + "\n"
    except (ValueError, TypeError) as e:
        raise ValueError(f"cannot write {os.fspath(path)!r}: {e}") from e
    return save_text(path, text, overwrite)


def save_csv(path: PathLike, header: Sequence[str], columns: Any, overwrite: bool = False) -> Path:
    """Write equal-length columns as CSV (a header row, floats in round-trip precision) with :func:`write_atomic`.

    Args:
        header: one name per column.
        columns: 2-D array-like, one entry per column: shape ``(len(header), n_rows)``.

    Raises:
        ValueError: columns do not match the header or are not 1-D of one length; and as :func:`write_atomic`.
    """
    cols = [np.asarray(c) for c in columns]
    if not cols or len(cols) != len(header) or any(c.ndim != 1 or len(c) != len(cols[0]) for c in cols):
        raise ValueError(f"cannot write {os.fspath(path)!r}: need {len(header)} 1-D columns of one length "
                         f"(got shapes {[c.shape for c in cols]})")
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
        raise ValueError(f"{os.fspath(path)!r}: figure format {fmt or '(no suffix)'!r} is not one of "
                         f"{', '.join(sorted(supported))}")
    return fmt


def save_figure(path: PathLike, fig: Any, overwrite: bool = False, dpi: float = 110) -> Path:
    """Save a Matplotlib figure, in the format named by the suffix, with :func:`write_atomic`.

    Raises:
        ValueError: unknown format (see :func:`figure_format`); and as :func:`write_atomic`.
    """
    fmt = figure_format(path, fig)
    return write_atomic(path, lambda fh: fig.savefig(fh, format=fmt, dpi=dpi), overwrite)


def save_npz(path: PathLike, arrays: Mapping[str, Any], meta: Mapping[str, Any], overwrite: bool = False) -> Path:
    """Write ``arrays`` and ``meta`` (JSON under the key ``meta``) to an ``.npz`` file with :func:`write_atomic`.

    Args:
        arrays: name -> numeric array (object arrays are refused: loading them would need pickle).
        meta: JSON-serialisable metadata (NumPy values converted), read back by :func:`load_npz_meta`.

    Raises:
        ValueError: an array is named ``meta`` or holds objects, or ``meta`` is not serialisable; and as
            :func:`write_atomic`.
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
    except ValueError as e:
        raise bad("has a 'meta' entry that is not valid JSON", e) from e
    if not isinstance(meta, dict):
        raise bad(f"has a 'meta' entry that is a JSON {type(meta).__name__}, not an object")
    return meta
