"""Safe output (jaxhoist.io): validation before work, one atomic writer, symlinks, races, umask, signals, full disks."""

import errno
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from jaxhoist import io

IO_FILE = Path(io.__file__)
# Children load io.py (and outputs.py beside it) as a stand-in package without running jaxhoist/__init__.py (no jax
# import: fast); numpy is stubbed where the interpreter lacks it.
PRELUDE = textwrap.dedent("""
    import importlib.util, json, os, sys, time, types
    try:
        import numpy
    except ImportError:
        sys.modules["numpy"] = types.ModuleType("numpy")
    pkg = types.ModuleType("jhpkg")
    pkg.__path__ = [os.path.dirname(os.path.abspath(sys.argv[1]))]
    sys.modules["jhpkg"] = pkg
    spec = importlib.util.spec_from_file_location("jhpkg.io", sys.argv[1])
    io = importlib.util.module_from_spec(spec)
    sys.modules["jhpkg.io"] = io
    spec.loader.exec_module(io)
""")


def child(code, *args, **kwargs):
    return subprocess.Popen(
        [
            kwargs.pop("python", sys.executable),
            "-c",
            PRELUDE + textwrap.dedent(code),
            kwargs.pop("io_file", str(IO_FILE)),
            *map(str, args),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def names(d):
    return sorted(p.name for p in Path(d).iterdir())


def write_npz(path, **entries):
    np.savez(path, **entries)


# --- check_outputs: every defect class, one line naming the option and the path -------------------------------
def _dir(t):
    (t / "d").mkdir()


def _file(t, name="a.npz"):
    (t / name).write_text("old")


def _hardlink(t):
    _file(t)
    os.link(t / "a.npz", t / "b.npz")


def _symlink(t):
    _file(t)
    os.symlink("a.npz", t / "b.npz")


def _fifo(t):
    os.mkfifo(t / "a.npz")


def _dangling(t):
    os.symlink(t / "victim", t / "a.npz")


def _dirlink(t):
    _dir(t)
    os.symlink("d", t / "dl")


CHECK_CASES = [  # id, setup, paths, overwrite, error (None: valid), words in the message
    ("same-name", None, {"--out": "a.npz", "--plot": "a.npz"}, False, ValueError, ["--out and --plot", "same file"]),
    ("dot-slash", None, {"--out": "./a.npz", "--plot": "a.npz"}, False, ValueError, ["--out and --plot"]),
    ("dot-dot", _dir, {"--out": "d/../a.npz", "--json": "a.npz"}, False, ValueError, ["--out and --json"]),
    ("hard-link", _hardlink, {"--out": "a.npz", "--plot": "b.npz"}, True, ValueError, ["--out and --plot"]),
    ("symlink", _symlink, {"--out": "a.npz", "--plot": "b.npz"}, True, ValueError, ["--out and --plot"]),
    ("directory", _dir, {"--out": "d"}, False, IsADirectoryError, ["--out", "'d'", "directory"]),
    ("dir-link", _dirlink, {"--out": "dl"}, True, IsADirectoryError, ["--out", "'dl'"]),
    ("trailing-slash", None, {"--out": "newname/"}, False, ValueError, ["--out", "'newname/'", "ends with '/'"]),
    ("missing-parent", None, {"--plot": "nope/a.png"}, False, FileNotFoundError, ["--plot", "'nope'", "not exist"]),
    ("parent-is-file", _file, {"--out": "a.npz/b.npz"}, False, NotADirectoryError, ["--out", "'a.npz'"]),
    ("exists", _file, {"--out": "a.npz"}, False, io.OutputExistsError, ["--out", "'a.npz'", "--overwrite"]),
    ("dangling-link", _dangling, {"--out": "a.npz"}, False, io.OutputExistsError, ["--out", "'a.npz'"]),
    ("fifo", _fifo, {"--out": "a.npz"}, True, ValueError, ["--out", "not a regular file"]),
    ("empty", None, {"--out": ""}, False, ValueError, ["--out", "empty"]),
    ("overwrite-ok", _file, {"--out": "a.npz", "--plot": None}, True, None, []),
    ("new-ok", _dir, {"--out": "d/a.npz", "--plot": "a.png"}, False, None, []),
]


@pytest.mark.parametrize(
    "setup,paths,overwrite,error,words", [c[1:] for c in CHECK_CASES], ids=[c[0] for c in CHECK_CASES]
)
def test_check_outputs(setup, paths, overwrite, error, words, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    if setup:
        setup(tmp_path)
    before = names(tmp_path)
    if error is None:
        got = io.check_outputs(paths, overwrite)
        assert got == {k: Path(v) for k, v in paths.items() if v is not None}
    else:
        with pytest.raises(error) as info:
            io.check_outputs(paths, overwrite)
        message = str(info.value)
        assert "\n" not in message and all(w in message for w in words), message
        assert isinstance(info.value, (ValueError, OSError))
    assert names(tmp_path) == before  # validation creates nothing (the probe file is gone)


def test_unwritable_parent_is_caught_by_the_probe(tmp_path, monkeypatch):
    # root on a read-only file system: os.access may say yes; creating the probe file fails.
    def rofs(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(io.tempfile, "mkstemp", rofs)
    with pytest.raises(PermissionError, match=r"^--out: cannot create files in .*read-only file system.*x.npz'$"):
        io.check_outputs({"--out": tmp_path / "x.npz"})


@pytest.fixture
def tmpfs(tmp_path):
    """A 64 KiB tmpfs (root only); skipped with the reason where mounting is impossible."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root and mount(8)")
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {proc.stderr.strip()}")
    yield mnt
    subprocess.run(["umount", str(mnt)], check=True)


def test_real_read_only_file_system(tmpfs, monkeypatch):
    subprocess.run(["mount", "-o", "remount,ro", str(tmpfs)], check=True)
    monkeypatch.setattr(io.os, "access", lambda *a, **k: True)  # pretend access() is fooled: the probe decides
    with pytest.raises(PermissionError, match="read-only file system"):
        io.check_outputs({"--out": tmpfs / "x.npz"})


def test_full_disk_leaves_nothing_and_names_the_path(tmpfs):
    out = tmpfs / "big.npz"
    with pytest.raises(io.OutputError, match=r"^cannot write '.*big.npz': No space left on device$") as info:
        io.save_npz(out, {"x": np.random.default_rng(0).random(200_000)}, {"a": 1})
    assert info.value.errno == errno.ENOSPC and names(tmpfs) == []
    io.save_npz(out, {"x": np.ones(3)}, {"a": 1})  # the space was freed
    assert names(tmpfs) == ["big.npz"]


@pytest.mark.parametrize("where", ["writer", "savez"])
def test_injected_enospc(where, tmp_path, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    out = tmp_path / "out.npz"
    with pytest.raises(io.OutputError, match=r"^cannot write '.*out.npz': No space left on device$"):
        if where == "writer":
            io.write_atomic(out, full)
        else:
            monkeypatch.setattr(io.np, "savez", full)
            io.save_npz(out, {"x": np.ones(3)}, {})
    assert names(tmp_path) == []


# --- symbolic links: never followed, never written through ------------------------------------------------------
@pytest.mark.parametrize("dangling", [False, True])
def test_symlink_at_destination_is_replaced_only_with_overwrite(dangling, tmp_path):
    victim, out = tmp_path / "victim", tmp_path / "plot.png"
    if not dangling:
        victim.write_text("precious")
    os.symlink(victim, out)
    with pytest.raises(io.OutputExistsError):
        io.save_text(out, "new")
    assert out.is_symlink() and (victim.read_text() == "precious" if not dangling else not victim.exists())
    io.save_text(out, "new", overwrite=True)
    assert not out.is_symlink() and out.read_text() == "new"
    assert victim.read_text() == "precious" if not dangling else not victim.exists()


def test_symlinks_planted_at_temporary_names_have_no_effect(tmp_path, monkeypatch):
    victim = tmp_path / "victim"
    victim.write_text("precious")
    planted = [".plot.png.tmp.png", ".plot.png.tmp", "plot.png.tmp", ".plot.png.AAAAAAAA.tmp"]
    for name in planted:
        os.symlink(victim, tmp_path / name)
    # Force mkstemp's first random name onto a planted link: O_EXCL refuses it and another name is drawn.
    monkeypatch.setattr(tempfile, "_get_candidate_names", lambda: iter(["AAAAAAAA", "BBBBBBBB"]))
    io.save_text(tmp_path / "plot.png", "new")
    assert victim.read_text() == "precious" and (tmp_path / "plot.png").read_text() == "new"
    assert all((tmp_path / n).is_symlink() for n in planted)
    assert names(tmp_path) == sorted([*planted, "plot.png", "victim"])


# --- races: exactly one writer wins each name, the other is told ------------------------------------------------
RACER = """
    out, me, go = sys.argv[2], sys.argv[3], sys.argv[4]
    while not os.path.exists(go):
        pass
    result = {}
    for i in range(40):
        def write(fh):
            fh.write(me.encode())
            time.sleep(0.001)
        try:
            io.write_atomic(os.path.join(out, f"r{i}.txt"), write)
            result[i] = "won"
        except io.OutputExistsError:
            result[i] = "exists"
    print(json.dumps(result))
"""


@pytest.mark.parametrize("hardlinks", [True, False])
def test_two_writers_racing_for_one_name(hardlinks, tmp_path):
    go = tmp_path / "go"
    out = tmp_path / "out"
    out.mkdir()
    nolink = "import errno\ndef nolink(*a, **k):\n    raise OSError(errno.EPERM, 'no')\nos.link = nolink\n"
    code = RACER if hardlinks else nolink + textwrap.dedent(RACER)  # the fallback: file systems without hard links
    procs = [child(code, out, me, go) for me in ("A", "B")]
    time.sleep(0.5)
    go.touch()
    results = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=60)
        assert p.returncode == 0, stderr
        results.append({int(k): v for k, v in json.loads(stdout).items()})
    for i in range(40):
        outcome = sorted([results[0][i], results[1][i]])
        assert outcome == ["exists", "won"], (i, outcome)
        winner = "A" if results[0][i] == "won" else "B"
        assert (out / f"r{i}.txt").read_text() == winner  # never silently replaced by the loser
    assert names(out) == sorted(f"r{i}.txt" for i in range(40))


# --- file mode follows the umask --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "umask,mode", [(0o027, 0o640), (0o077, 0o600), (0o002, 0o664), (0o022, 0o644)], ids=["027", "077", "002", "022"]
)
def test_mode_follows_umask(umask, mode, tmp_path):
    p = child(
        """
        os.umask(int(sys.argv[2], 8))
        io.write_atomic(sys.argv[3], lambda fh: fh.write(b"x"))
        print(oct(os.umask(0)))
    """,
        oct(umask),
        tmp_path / "f.txt",
    )
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 0, stderr
    assert stat.S_IMODE(os.stat(tmp_path / "f.txt").st_mode) == mode
    assert int(stdout, 8) == umask  # reading the umask left it alone


# --- signals during a write leave no temporary file ------------------------------------------------------------
SLOW_WRITER = """
    import signal
    # The signals' default dispositions: a test run started in the background of a
    # non-interactive shell hands its children SIGINT ignored, and the writer rightly leaves an
    # ignored signal ignored (jaxhoist.io), which is not what this test is about.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    def write(fh):
        for _ in range(3000):
            fh.write(b"x" * 1024)
            fh.flush()
            time.sleep(0.01)
    io.write_atomic(sys.argv[2], write)
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_during_write_removes_the_temporary_file(sig, tmp_path):
    before = signal.getsignal(sig)
    p = child(SLOW_WRITER, tmp_path / "big.bin")
    deadline = time.monotonic() + 30
    while not any(n.endswith(".tmp") for n in names(tmp_path)):
        assert p.poll() is None and time.monotonic() < deadline, p.stderr.read() if p.poll() is not None else "slow"
        time.sleep(0.02)
    time.sleep(0.1)
    p.send_signal(sig)
    p.communicate(timeout=30)
    assert p.returncode == -sig  # it still dies the way that signal kills
    assert names(tmp_path) == []
    assert signal.getsignal(sig) is before


def test_handlers_are_restored_and_errors_propagate(tmp_path):
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}

    def fail(fh):
        fh.write(b"partial")
        raise RuntimeError("bug in a writer")

    with pytest.raises(RuntimeError, match="bug in a writer"):
        io.write_atomic(tmp_path / "x", fail)
    io.write_atomic(tmp_path / "y", lambda fh: fh.write(b"ok"))
    assert {s: signal.getsignal(s) for s in before} == before and names(tmp_path) == ["y"]


def _runs(python, drop):
    try:
        return subprocess.run([python, "-c", "pass"], capture_output=True, **drop).returncode == 0
    except OSError:  # e.g. the interpreter lies under root's home
        return False


# --- read-only directory for an unprivileged user ---------------------------------------------------------------
def test_read_only_directory_unprivileged(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("needs root to drop to the 'nobody' user (65534)")
    base = Path(tempfile.mkdtemp(prefix="jaxhoist-io-"))
    try:
        os.chmod(base, 0o755)
        shutil.copy(IO_FILE, base / "io.py")
        shutil.copy(IO_FILE.with_name("outputs.py"), base / "outputs.py")
        for name in ("io.py", "outputs.py"):
            os.chmod(base / name, 0o644)
        (base / "ro").mkdir(mode=0o555)
        (base / "rw").mkdir()
        (base / "secret.npz").write_bytes(GOOD)
        os.chmod(base / "secret.npz", 0o600)
        os.chmod(base / "ro", 0o555)
        os.chmod(base / "rw", 0o777)
        drop = {"user": 65534, "group": 65534, "extra_groups": [], "cwd": base}
        pythons = [py for py in (sys.executable, shutil.which("python3", path=os.defpath)) if py and _runs(py, drop)]
        if not pythons:
            pytest.skip("no Python interpreter the 'nobody' user can run")
        p = child(
            """
            out = []
            for d in ("ro", "rw"):
                try:
                    io.check_outputs({"--out": os.path.join(d, "x.npz")})
                    io.write_atomic(os.path.join(d, "x.npz"), lambda fh: fh.write(b"x"))
                    out.append("ok")
                except OSError as e:
                    out.append(f"{type(e).__name__}: {e}")
            try:
                io.load_npz_meta("secret.npz")
            except PermissionError as e:
                out.append(str(e))
            print(json.dumps([os.geteuid()] + out))
        """,
            python=pythons[0],
            io_file=base / "io.py",
            **drop,
        )
        stdout, stderr = p.communicate(timeout=60)
        assert p.returncode == 0, stderr
        uid, ro, rw, secret = json.loads(stdout)
        assert secret == "cannot read 'secret.npz': Permission denied"
        assert uid == 65534 and rw == "ok" and (base / "rw" / "x.npz").exists()
        assert ro.startswith("PermissionError: --out: cannot create files in 'ro'") and "'ro/x.npz'" in ro, ro
        assert names(base / "ro") == []
    finally:
        shutil.rmtree(base)


# --- directory outputs: validated first, created only when asked -------------------------------------------------
DIR_CASES = [  # id, setup, directory, names, overwrite, error
    ("new", None, "rep", ["a.json", "b.csv"], False, None),
    ("existing-empty", _dir, "d", ["a.json"], False, None),
    ("file-in-the-way", _file, "a.npz", ["a.json"], False, NotADirectoryError),
    ("missing-parent", None, "no/rep", ["a.json"], False, FileNotFoundError),
    ("bad-name", None, "rep", ["x/a.json"], False, ValueError),
    ("repeated-name", None, "rep", ["a.json", "a.json"], False, ValueError),
]


@pytest.mark.parametrize(
    "setup,directory,files,overwrite,error", [c[1:] for c in DIR_CASES], ids=[c[0] for c in DIR_CASES]
)
def test_prepare_output_dir(setup, directory, files, overwrite, error, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    if setup:
        setup(tmp_path)
    before = names(tmp_path)
    if error is not None:
        with pytest.raises(error, match="--out"):
            io.prepare_output_dir(directory, files, overwrite)
        assert names(tmp_path) == before
        return
    got = io.prepare_output_dir(directory, files, overwrite)
    assert names(tmp_path) == before  # validation creates no folder
    assert got == Path(directory)
    assert io.make_output_dir(got) == got and got.is_dir()
    for n in files:
        io.save_text(got / n, n)
    with pytest.raises(io.OutputExistsError, match=f"--out: output file '{directory}/{files[0]}' exists"):
        io.prepare_output_dir(directory, files)
    assert io.prepare_output_dir(directory, files, overwrite=True) == got
    (tmp_path / "plain").write_text("")
    with pytest.raises(NotADirectoryError, match="'plain' exists and is not a directory"):
        io.make_output_dir("plain")


# --- save_* -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "obj,where",
    [
        (float("nan"), "the top level"),
        ({"a": [1.0, float("inf")]}, "['a'][1]"),
        ({"m": np.array([0.0, np.nan])}, "['m'][1]"),
    ],
)
def test_json_refuses_nan_naming_the_path(obj, where, tmp_path):
    with pytest.raises(ValueError, match=r"^cannot write '.*s.json': .* at " + where.replace("[", r"\[")):
        io.save_json(tmp_path / "s.json", obj)
    assert names(tmp_path) == []


def test_json_csv_figure_round_trip(tmp_path):
    obj = {"n": np.int64(3), "x": np.float64(0.1), "v": np.arange(3.0), "ok": np.bool_(True), "s": "t"}
    io.save_json(tmp_path / "s.json", obj)
    text = (tmp_path / "s.json").read_text()
    assert json.loads(text) == {"n": 3, "x": 0.1, "v": [0.0, 1.0, 2.0], "ok": True, "s": "t"} and "\n  " in text
    t, T = np.linspace(0, 1, 7), np.random.default_rng(1).random(7)
    io.save_csv(tmp_path / "ts.csv", ["t_s", "T_N"], [t, T])
    lines = (tmp_path / "ts.csv").read_text().splitlines()
    assert lines[0] == "t_s,T_N" and len(lines) == 8
    np.testing.assert_array_equal(np.loadtxt(tmp_path / "ts.csv", delimiter=",", skiprows=1), np.stack([t, T], 1))
    with pytest.raises(ValueError, match=r"ts2\.csv"):
        io.save_csv(tmp_path / "ts2.csv", ["t_s", "T_N"], [t, T[:3]])
    from matplotlib.figure import Figure

    fig = Figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    io.save_figure(tmp_path / "f.png", fig)
    io.save_figure(tmp_path / "f.svg", fig)
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in (tmp_path / "f.svg").read_bytes()
    with pytest.raises(ValueError, match=r"f\.xyz': figure format 'xyz' is not one of"):
        io.save_figure(tmp_path / "f.xyz", fig)
    assert names(tmp_path) == ["f.png", "f.svg", "s.json", "ts.csv"]
    with pytest.raises(io.OutputExistsError):
        io.save_figure(tmp_path / "f.png", fig)


# --- load_npz_meta: one-line errors naming the path -------------------------------------------------------------
def _npz_bytes(**entries):
    import io as stdio

    buf = stdio.BytesIO()
    np.savez(buf, **entries)
    return buf.getvalue()


GOOD = _npz_bytes(x=np.ones(3), meta=np.asarray(json.dumps({"case": {"a": 1}})))
LOAD_CASES = [  # id, how to make the file, error, words
    ("missing", None, FileNotFoundError, "does not exist"),
    ("directory", "dir", IsADirectoryError, "is a directory"),
    ("not-a-zip", b"hello, I am text\n" * 4, io.CorruptOutputError, "not a readable .npz"),
    ("empty", b"", io.CorruptOutputError, "not a readable .npz"),
    ("truncated", GOOD[: len(GOOD) // 2], io.CorruptOutputError, "not a readable .npz"),
    ("no-meta", _npz_bytes(x=np.ones(3)), io.CorruptOutputError, "no 'meta' entry"),
    ("broken-json", _npz_bytes(meta=np.asarray('{"case": ')), io.CorruptOutputError, "not valid JSON"),
    ("json-list", _npz_bytes(meta=np.asarray("[1, 2]")), io.CorruptOutputError, "JSON list, not an object"),
    ("numeric-meta", _npz_bytes(meta=np.ones(2)), io.CorruptOutputError, "not a JSON string"),
    ("pickled-meta", _npz_bytes(meta=np.asarray([{"a": 1}], dtype=object)), io.CorruptOutputError, "unreadable"),
    ("npy", b"npy", io.CorruptOutputError, "single .npy array"),
    ("good", GOOD, None, None),
]


@pytest.mark.parametrize("content,error,words", [c[1:] for c in LOAD_CASES], ids=[c[0] for c in LOAD_CASES])
def test_load_npz_meta(content, error, words, tmp_path):
    path = tmp_path / "run.npz"
    if content == "dir":
        path.mkdir()
    elif content == b"npy":
        with open(path, "wb") as fh:
            np.save(fh, np.ones(3))
    elif content is not None:
        path.write_bytes(content)
    if error is None:
        assert io.load_npz_meta(path) == {"case": {"a": 1}}
        return
    with pytest.raises(error) as info:
        io.load_npz_meta(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message and words in message, message


def test_unreadable_npz_and_save_npz_round_trip(tmp_path):
    out = tmp_path / "run.npz"
    io.save_npz(out, {"x": np.arange(4.0)}, {"case": {"xi": np.array([0.0, 1e-3])}, "n": np.int32(2)})
    assert io.load_npz_meta(out) == {"case": {"xi": [0.0, 0.001]}, "n": 2}
    with zipfile.ZipFile(out) as z:
        assert sorted(z.namelist()) == ["meta.npy", "x.npy"]
    with pytest.raises(ValueError, match="'meta'"):
        io.save_npz(tmp_path / "b.npz", {"meta": np.ones(1)}, {})
    if os.geteuid() != 0:  # root reads anything: the unprivileged case is covered by the nobody test's approach
        os.chmod(out, 0)
        with pytest.raises(PermissionError, match="cannot read"):
            io.load_npz_meta(out)
