"""Output paths: validate every output of a command before any work is done.

`check_outputs` (files, also refusing two options naming one file), `prepare_output_dir`
(a directory output and its files) and `make_output_dir`. Nothing is created by the checks
(a probe file that tests the directory really accepts files is removed at once). Every error is one
line naming the option and the path, and a ``ValueError`` or ``OSError`` subclass. Writing is
`jaxhoist.io`'s job (`jaxhoist.io.write_atomic`).
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

PathLike = str | os.PathLike


class OutputExistsError(FileExistsError):
    """An output file exists and overwriting was not requested (or another writer placed it first)."""


class OutputError(OSError):
    """Writing an output failed (full disk, I/O error, ...); the temporary file has been removed."""


def stat_or_none(path: PathLike, follow: bool = True) -> os.stat_result | None:
    """``os.stat(path)`` (``follow``: through a final symbolic link), or None when it fails."""
    try:
        return os.stat(path, follow_symlinks=follow)
    except (OSError, ValueError):
        return None


def exists_error(pre: str, text: str) -> OutputExistsError:
    """The error for an existing output ``text`` (``pre``: the option prefix, e.g. ``"--out: "``)."""
    return OutputExistsError(f"{pre}output file {text!r} exists; pass --overwrite (overwrite=True) to replace it")


def check_directory(pre: str, directory: Path, text: str, probe: bool = True) -> None:
    """Raise unless ``directory`` is an existing directory in which files can be created."""
    st = stat_or_none(directory)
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


def validate_output(option: str | None, path: PathLike | None, overwrite: bool, probe: bool = True) -> Path:
    """Checks for one output file (see `check_outputs`); ``probe``: really create (and remove) a file."""
    pre, text = f"{option}: " if option else "", os.fsdecode(os.fspath(path)) if path is not None else ""
    if not text:
        raise ValueError(f"{pre}the output path is empty")
    target, link = stat_or_none(text), stat_or_none(text, follow=False)
    if target is not None and stat.S_ISDIR(target.st_mode):
        raise IsADirectoryError(f"{pre}{text!r} is a directory; name an output file")
    if text.endswith(("/", os.sep)):
        raise ValueError(f"{pre}{text!r} ends with '/', which names a directory; name an output file")
    if link is not None and not overwrite:
        raise exists_error(pre, text)
    if link is not None and not (stat.S_ISREG(link.st_mode) or stat.S_ISLNK(link.st_mode)):
        raise ValueError(f"{pre}{text!r} is not a regular file (device, FIFO, socket); not replacing it")
    check_directory(pre, Path(text).parent, text, probe=probe)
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
        if (st := stat_or_none(p)) is not None:
            keys.add(("inode", st.st_dev, st.st_ino))  # hard links and symbolic links to one file
        for key in keys:
            if key in seen:
                first, q = seen[key]
                raise ValueError(
                    f"{first} and {option} name the same file ({os.fspath(q)!r} and {os.fspath(p)!r}); "
                    "give each output its own path"
                )
            seen[key] = (option, p)
    return {option: validate_output(option, p, overwrite) for option, p in given.items()}


def check_writable(path: PathLike, overwrite: bool = False) -> Path:
    """Validate one output path: `check_outputs` for a single file, with messages naming no option."""
    return validate_output(None, path, overwrite)


def prepare_output_dir(path: PathLike, names: Iterable[str], overwrite: bool = False, option: str = "--out") -> Path:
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
    directory, st = Path(text), stat_or_none(text)
    if st is None:
        if stat_or_none(text, follow=False) is not None:
            raise FileNotFoundError(f"{pre}{text!r} is a broken symbolic link")
        check_directory(pre, directory.parent, text)
        return directory
    if not stat.S_ISDIR(st.st_mode):
        raise NotADirectoryError(f"{pre}{text!r} exists and is not a directory")
    check_directory(pre, directory, text)
    for name in names:
        validate_output(option, directory / name, overwrite, probe=False)
    return directory


def make_output_dir(path: PathLike) -> Path:
    """Create (and return) an output directory validated by `prepare_output_dir`; it may exist already.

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
