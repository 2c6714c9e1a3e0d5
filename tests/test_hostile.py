"""Hostile and careless input (issue "hostile input and unsafe output"): every defect class, table-driven.

Each CLI case runs in a folder holding a victim file, a symbolic link to it, an existing output, a directory, a
FIFO and broken input files; it must exit 2 with one line on stderr naming the option, field or path, and leave
the folder exactly as it was. Huge values must be answered in well under a second (input-validation latency).
Almost every case fails before any simulation; the few that simulate use 0.2 s runs of 2-element ropes.
"""

import errno
import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import jaxhoist as jh
from jaxhoist import casefile, io, limits, metrics
from jaxhoist.cli import main
from jaxhoist.result import nan_tangent_unless

P = jh.HoistParams.paper()
GOOD_META = json.dumps({"case": casefile.paper_case()})


def _npz(path, meta=None, **arrays):
    payload = dict(arrays)
    if meta is not None:
        payload["meta"] = np.asarray(meta)
    np.savez(path, **payload)


def make_folder(d: Path) -> None:
    """The victims and the broken inputs every case may refer to."""
    (d / "victim.txt").write_text("precious")
    os.symlink("victim.txt", d / "link.npz")
    (d / "existing.npz").write_text("old output")
    (d / "adir").mkdir()
    os.mkfifo(d / "fifo.npz")
    files = {
        "binary.toml": b"\x89PNG\r\n\x1a\n\x00\xff\xfe",
        "huge_n.toml": b"[solver]\nn_elements = 10000000000000000000\n",
        "float_n.toml": b"[solver]\nn_elements = 1e19\n",
        "kind.toml": b'[profile]\nkind = "warp"\n',
        "key.toml": b'[profile]\nkind = "trapezoidal"\nj_max = 1.0\n',
        "nobase.toml": b'[profile]\nkind = "emergency-stop"\nt_trip = 1.0\ndeceleration = 2.0\n',
        "deep.toml": "".join(
            f'[profile{".base" * i}]\nkind = "emergency-stop"\nt_trip = 1.0\ndeceleration = 2.0\n' for i in range(7)
        ).encode(),
        "deep_array.toml": b"x = " + b"[" * 50000 + b"]" * 50000 + b"\n",
        "csv_missing.toml": b'[profile]\nkind = "tabulated"\ncsv = "nothere.csv"\n',
        "csv_and_t.toml": b'[profile]\nkind = "tabulated"\ncsv = "good.csv"\nt = [0.0, 1.0]\n',
        "direction.toml": b'[profile]\ndirection = "sideways"\n',
        "dev_nan.toml": b"[deviation]\nxi = [0.0, nan]\n",
        "table.toml": b"params = 5\n",
        "ropes.toml": b"[params]\nn_ropes = 100000\n",
        "length.toml": b"[profile]\nl_max = 1e300\n",
        "complex_like.toml": b'[params]\nQa = "1e8+1j"\n',
        "constant.toml": b'[profile]\nkind = "constant"\nlength = 300.0\nduration = 10.0\n',
        "tabulated.toml": b'[profile]\nkind = "tabulated"\nt = [0.0, 1.0, 2.0, 3.0]\nl = [30.0, 31.0, 33.0, 36.0]\n',
        "good.csv": b"t,l\n0,30\n1,31\n2,33\n3,36\n",
        "header.csv": b"time,len\n0,30\n1,31\n2,33\n3,36\n",
        "short.csv": b"t,l\n0,30\n1,31\n",
        "nan.csv": b"t,l\n0,30\n1,nan\n2,33\n3,36\n",
        "tv.csv": b"t,v\n0,0\n1,1\n2,2\n3,3\n",
        "binary.csv": b"\xff\xfe\x00t,l\n",
        "text.npz": b"this is not a zip archive\n",
        "empty.npz": b"",
    }
    for name, data in files.items():
        (d / name).write_bytes(data)
    _npz(d / "good.npz", GOOD_META, x=np.ones(3))
    (d / "truncated.npz").write_bytes((d / "good.npz").read_bytes()[:200])
    _npz(d / "case5.npz", json.dumps({"case": 5}))
    _npz(d / "case_list.npz", json.dumps({"case": [1, 2]}))
    _npz(d / "broken_json.npz", '{"case": ')
    _npz(d / "no_case.npz", json.dumps({"params": {}}))
    _npz(d / "no_meta.npz", None, x=np.ones(3))
    _npz(d / "huge_n.npz", json.dumps({"case": {"solver": {"n_elements": 10**19}}}))
    _npz(d / "float_n.npz", json.dumps({"case": {"solver": {"n_elements": 1e19}}}))
    _npz(d / "deep_json.npz", "[" * 100000 + "]" * 100000)
    _npz(d / "bad_profile.npz", json.dumps({"case": {"profile": {"kind": "emergency-stop", "base": 5}}}))


def snapshot(d: Path) -> dict:
    """Everything in the folder (recursively): kind, content of regular files, link targets, modes."""
    out = {}
    for root, dirs, files in os.walk(d):
        for name in dirs + files:
            p = Path(root) / name
            st_ = os.lstat(p)
            if stat.S_ISLNK(st_.st_mode):
                out[str(p.relative_to(d))] = ("link", os.readlink(p))
            elif stat.S_ISREG(st_.st_mode):
                out[str(p.relative_to(d))] = ("file", p.read_bytes(), stat.S_IMODE(st_.st_mode))
            else:
                out[str(p.relative_to(d))] = ("other", stat.S_IFMT(st_.st_mode))
    return out


S = ["simulate", "--quiet"]
# id, argv, words that the one line must hold, huge (answered in < 1 s)
CLI_CASES = [
    # 8. resource exhaustion: documented limits, in well under a second
    ("t-end-1e30", [*S, "--t-end", "1e30", "--out", "x.npz"], ["--t-end", "10,000,000 steps"], True),
    ("t-end-1e308", [*S, "--t-end", "1e308", "--out", "x.npz"], ["--t-end", "steps"], True),
    ("n-elements-1e5", [*S, "--n-elements", "100000", "--out", "x.npz"], ["--n-elements", "1,000"], True),
    ("n-elements-1e20", [*S, "--n-elements", "100000000000000000000", "--out", "x.npz"], ["--n-elements"], True),
    ("record-dt-inf", [*S, "--record-dt", "inf", "--out", "x.npz"], ["--record-dt", "inf"], True),
    ("record-dt-nan", [*S, "--record-dt", "nan", "--out", "x.npz"], ["--record-dt", "nan"], True),
    ("record-dt-1e300", [*S, "--record-dt", "1e300", "--out", "x.npz"], ["--record-dt"], True),
    ("l-max-1e308", [*S, "--l-max", "1e308", "--out", "x.npz"], ["--l-max", "20000 m"], True),
    ("dt-1e-300", [*S, "--dt", "1e-300", "--out", "x.npz"], ["dt", "steps"], True),
    ("dt-inf", [*S, "--dt", "inf", "--out", "x.npz"], ["dt"], True),
    ("dt-nan", [*S, "--dt", "nan", "--out", "x.npz"], ["dt"], True),
    ("a-max-1e12", [*S, "--a-max", "1e12", "--out", "x.npz"], ["phase", "a_max"], True),
    ("a-max-1e9", [*S, "--a-max", "1e9", "--out", "x.npz"], ["phase", "a_max"], True),
    ("v-max-inf", [*S, "--v-max", "inf", "--out", "x.npz"], ["v_max"], True),
    ("xi-nan", [*S, "--xi", "nan", "--out", "x.npz"], ["xi", "nan"], True),
    ("xi-complex", [*S, "--xi", "1e-3+1e-3j", "--out", "x.npz"], ["--xi"], True),
    ("kappa-inf", [*S, "--kappa-s", "inf", "--out", "x.npz"], ["kappa_s"], True),
    ("kappa-negative", [*S, "--kappa-s=-0.1", "--out", "x.npz"], ["kappa_s"], False),
    # 2, 9. outputs: checked before any work, one line naming the path
    ("out-directory", [*S, "--out", "adir"], ["--out", "'adir'", "directory"], False),
    ("out-trailing-slash", [*S, "--out", "newname/"], ["--out", "'newname/'"], False),
    ("out-missing-parent", [*S, "--out", "nope/x.npz"], ["--out", "'nope'"], False),
    ("out-empty", [*S, "--out", ""], ["--out", "empty"], False),
    ("out-exists", [*S, "--out", "existing.npz"], ["--out", "'existing.npz'", "--overwrite"], False),
    ("out-symlink", [*S, "--out", "link.npz"], ["--out", "'link.npz'", "exists"], False),
    ("out-fifo", [*S, "--out", "fifo.npz", "--overwrite"], ["--out", "not a regular file"], False),
    ("out-required", ["simulate"], ["--out"], False),
    # case files: one line naming the file and the key
    ("config-binary", [*S, "--config", "binary.toml", "--out", "x.npz"], ["binary.toml", "UTF-8"], False),
    ("config-directory", [*S, "--config", "adir", "--out", "x.npz"], ["'adir'", "directory"], False),
    ("config-missing", [*S, "--config", "none.toml", "--out", "x.npz"], ["none.toml", "does not exist"], False),
    ("config-huge-n", [*S, "--config", "huge_n.toml", "--out", "x.npz"], ["huge_n.toml", "n_elements"], True),
    ("config-float-n", [*S, "--config", "float_n.toml", "--out", "x.npz"], ["solver.n_elements", "type"], True),
    ("config-kind", [*S, "--config", "kind.toml", "--out", "x.npz"], ["profile.kind", "'warp'"], False),
    ("config-key", [*S, "--config", "key.toml", "--out", "x.npz"], ["profile.j_max"], False),
    ("config-no-base", [*S, "--config", "nobase.toml", "--out", "x.npz"], ["profile", "'base'"], False),
    ("config-deep", [*S, "--config", "deep.toml", "--out", "x.npz"], ["deep.toml", "deeper"], True),
    ("config-deep-array", [*S, "--config", "deep_array.toml", "--out", "x.npz"], ["deep_array.toml"], True),
    ("config-csv-missing", [*S, "--config", "csv_missing.toml", "--out", "x.npz"], ["nothere.csv"], False),
    ("config-csv-and-t", [*S, "--config", "csv_and_t.toml", "--out", "x.npz"], ["csv", "not both"], False),
    ("config-direction", [*S, "--config", "direction.toml", "--out", "x.npz"], ["profile.direction"], False),
    ("config-dev-nan", [*S, "--config", "dev_nan.toml", "--out", "x.npz"], ["xi", "nan"], False),
    ("config-table", [*S, "--config", "table.toml", "--out", "x.npz"], ["table.toml", "params"], False),
    ("config-ropes", [*S, "--config", "ropes.toml", "--out", "x.npz"], ["n_ropes", "limit"], True),
    ("config-length", [*S, "--config", "length.toml", "--out", "x.npz"], ["l_max", "longest rope"], True),
    ("config-string-number", [*S, "--config", "complex_like.toml", "--out", "x.npz"], ["params.Qa"], False),
    (
        "config-v-max-on-constant",
        [*S, "--config", "constant.toml", "--v-max", "3", "--out", "x.npz"],
        ["--v-max", "'constant'"],
        False,
    ),
    (
        "config-j-max-on-tabulated",
        [*S, "--config", "tabulated.toml", "--j-max", "1", "--out", "x.npz"],
        ["--j-max", "'tabulated'"],
        False,
    ),
    # --from: broken outputs, one line naming the path
    ("from-truncated", [*S, "--from", "truncated.npz", "--out", "x.npz"], ["'truncated.npz'", "not a readable"], False),
    ("from-text", [*S, "--from", "text.npz", "--out", "x.npz"], ["'text.npz'"], False),
    ("from-empty", [*S, "--from", "empty.npz", "--out", "x.npz"], ["'empty.npz'"], False),
    ("from-case-5", [*S, "--from", "case5.npz", "--out", "x.npz"], ["case5.npz", "table of tables"], False),
    ("from-case-list", [*S, "--from", "case_list.npz", "--out", "x.npz"], ["case_list.npz", "list"], False),
    ("from-broken-json", [*S, "--from", "broken_json.npz", "--out", "x.npz"], ["broken_json.npz", "JSON"], False),
    ("from-no-case", [*S, "--from", "no_case.npz", "--out", "x.npz"], ["no_case.npz", "does not record"], False),
    ("from-no-meta", [*S, "--from", "no_meta.npz", "--out", "x.npz"], ["no_meta.npz", "'meta'"], False),
    ("from-huge-n", [*S, "--from", "huge_n.npz", "--out", "x.npz"], ["huge_n.npz", "n_elements"], True),
    ("from-float-n", [*S, "--from", "float_n.npz", "--out", "x.npz"], ["float_n.npz", "n_elements"], True),
    ("from-deep-json", [*S, "--from", "deep_json.npz", "--out", "x.npz"], ["deep_json.npz"], True),
    ("from-bad-profile", [*S, "--from", "bad_profile.npz", "--out", "x.npz"], ["profile.base"], False),
    ("from-directory", [*S, "--from", "adir", "--out", "x.npz"], ["'adir'", "directory"], False),
    ("from-missing", [*S, "--from", "none.npz", "--out", "x.npz"], ["'none.npz'", "does not exist"], False),
    # profile options: clear errors for options that do not apply
    ("csv-missing", [*S, "--profile-csv", "none.csv", "--out", "x.npz"], ["'none.csv'"], False),
    ("csv-header", [*S, "--profile-csv", "header.csv", "--out", "x.npz"], ["header.csv", "header"], False),
    ("csv-short", [*S, "--profile-csv", "short.csv", "--out", "x.npz"], ["short.csv", "at least 4"], False),
    ("csv-nan", [*S, "--profile-csv", "nan.csv", "--out", "x.npz"], ["nan.csv", "row 3"], False),
    ("csv-binary", [*S, "--profile-csv", "binary.csv", "--out", "x.npz"], ["binary.csv", "UTF-8"], False),
    ("csv-tv-no-l0", [*S, "--profile-csv", "tv.csv", "--out", "x.npz"], ["tv.csv", "l0"], False),
    ("csv-tl-with-l0", [*S, "--profile-csv", "good.csv", "--l0", "30", "--out", "x.npz"], ["good.csv", "l0"], False),
    ("csv-with-v-max", [*S, "--profile-csv", "good.csv", "--v-max", "3", "--out", "x.npz"], ["--v-max"], False),
    ("csv-with-j-max", [*S, "--profile-csv", "good.csv", "--j-max", "1", "--out", "x.npz"], ["--j-max"], False),
    ("j-max-zero", [*S, "--j-max", "0", "--out", "x.npz"], ["j_max"], False),
    ("j-max-nan", [*S, "--j-max", "nan", "--out", "x.npz"], ["j_max", "nan"], False),
    ("direction-choice", [*S, "--direction", "up", "--out", "x.npz"], ["--direction"], False),
    ("brake-without-trip", [*S, "--brake-deceleration", "3", "--out", "x.npz"], ["--trip-time"], False),
    ("trip-without-brake", [*S, "--trip-time", "3", "--out", "x.npz"], ["--brake-deceleration"], False),
    ("trip-after-end", [*S, "--trip-time", "1e9", "--brake-deceleration", "3", "--out", "x.npz"], ["t_trip"], True),
    ("brake-zero", [*S, "--trip-time", "3", "--brake-deceleration", "0", "--out", "x.npz"], ["deceleration"], False),
    (
        "brake-delay-negative",
        [*S, "--trip-time", "3", "--brake-deceleration", "2", "--brake-delay=-1", "--out", "x.npz"],
        ["delay"],
        False,
    ),
    ("brake-1e12", [*S, "--trip-time", "3", "--brake-deceleration", "1e12", "--out", "x.npz"], ["phase"], True),
    ("rho-inf-newmark", [*S, "--rho-inf", "0.5", "--out", "x.npz"], ["--rho-inf"], False),
    # 5. sweeps: validated before simulating (grids, designs, outputs, the settling time)
    ("sweep-huge-count", ["sweep", "--xi", "0:0.002:99999999999", "--out", "x.npz"], ["--xi", "100,000"], True),
    ("sweep-xi-nan", ["sweep", "--xi", "0:nan:3", "--out", "x.npz"], ["--xi", "finite"], True),
    ("sweep-xi-inf", ["sweep", "--xi", "0:inf:3", "--out", "x.npz"], ["--xi", "finite"], True),
    ("sweep-kappa-negative", ["sweep", "--kappa-s=-0.1:0:3", "--out", "x.npz"], ["--kappa-s", "kappa_s"], False),
    ("sweep-xi-below-1", ["sweep", "--xi=-2:0:3", "--out", "x.npz"], ["--xi", "> -1"], False),
    (
        "sweep-product",
        ["sweep", "--xi", "0:1e-3:1000", "--kappa-s", "0:1e-3:1000", "--out", "x.npz"],
        ["designs", "100,000"],
        True,
    ),
    ("sweep-memory", ["sweep", "--xi", "0:1e-3:90000", "--out", "x.npz"], ["memory", "designs"], True),
    ("sweep-same-path", ["sweep", "--xi", "0:1e-3:3", "--out", "x", "--plot", "x"], ["--out and --plot"], False),
    (
        "sweep-same-file-link",
        ["sweep", "--xi", "0:1e-3:3", "--out", "victim.txt", "--plot", "link.npz", "--overwrite"],
        ["--out and --plot", "same file"],
        False,
    ),
    (
        "sweep-plot-format",
        ["sweep", "--xi", "0:1e-3:3", "--out", "x.npz", "--plot", "x.xyz"],
        ["--plot", "'xyz'"],
        False,
    ),
    ("sweep-t-end-settle", ["sweep", "--xi", "0:1e-3:3", "--t-end", "2", "--out", "x.npz"], ["--t-end", "5 s"], False),
    (
        "sweep-constant-settle",
        ["sweep", "--xi", "0:1e-3:3", "--config", "tabulated.toml", "--out", "x.npz"],
        ["duration", "5 s"],
        False,
    ),
    (
        "sweep-n-elements",
        ["sweep", "--xi", "0:1e-3:3", "--n-elements", "100000", "--out", "x.npz"],
        ["--n-elements"],
        True,
    ),
    ("sweep-chunk-size", ["sweep", "--xi", "0:1e-3:3", "--chunk-size", "0", "--out", "x.npz"], ["--chunk-size"], False),
    ("sweep-no-grid", ["sweep", "--out", "x.npz"], ["grid"], False),
    ("sweep-out-exists", ["sweep", "--xi", "0:1e-3:3", "--out", "existing.npz"], ["'existing.npz'"], False),
    (
        "sweep-config-binary",
        ["sweep", "--xi", "0:1e-3:3", "--config", "binary.toml", "--out", "x.npz"],
        ["binary.toml"],
        False,
    ),
    # 9. tolerance: every option checked before the design
    ("tolerance-verify-negative", ["tolerance", "--verify=-1", "--out", "x.json"], ["--verify"], False),
    ("tolerance-same-path", ["tolerance", "--out", "x.json", "--plot", "./x.json"], ["--out and --plot"], False),
    ("tolerance-plot-format", ["tolerance", "--out", "x.json", "--plot", "p.nope"], ["--plot", "'nope'"], False),
    ("tolerance-samples-few", ["tolerance", "--samples", "5", "--out", "x.json"], ["--samples", ">= 20"], False),
    ("tolerance-samples-huge", ["tolerance", "--samples", "1000000000", "--out", "x.json"], ["--samples"], True),
    ("tolerance-samples-memory", ["tolerance", "--samples", "90000", "--out", "x.json"], ["--samples", "memory"], True),
    ("tolerance-verify-huge", ["tolerance", "--verify", "1000000000", "--out", "x.json"], ["--verify"], True),
    ("tolerance-t-end-settle", ["tolerance", "--t-end", "3", "--out", "x.json"], ["--t-end", "5 s"], False),
    ("tolerance-limit-nan", ["tolerance", "--limit", "nan", "--out", "x.json"], ["--limit"], False),
    ("tolerance-limit-2", ["tolerance", "--limit", "2", "--out", "x.json"], ["--limit"], False),
    ("tolerance-c-xi", ["tolerance", "--c-xi", "-1", "--out", "x.json"], ["--c-xi"], False),
    ("tolerance-dt", ["tolerance", "--dt", "0", "--out", "x.json"], ["--dt"], False),
    # frequencies
    ("freq-n-elements", ["frequencies", "--n-elements", "100000", "--out", "x.npz"], ["--n-elements"], True),
    (
        "freq-along-and-lengths",
        ["frequencies", "--along", "--lengths", "30", "--out", "x.npz"],
        ["--lengths", "--along"],
        False,
    ),
    ("freq-count", ["frequencies", "--count", "100000", "--out", "x.npz"], ["--count"], False),
    ("freq-points-0", ["frequencies", "--along", "--points", "0", "--out", "x.npz"], ["--points"], False),
    ("freq-points-huge", ["frequencies", "--along", "--points", "1000000000", "--out", "x.npz"], ["--points"], True),
    (
        "freq-along-memory",
        ["frequencies", "--along", "--points", "90000", "--n-elements", "300", "--out", "x.npz"],
        ["--along", "memory"],
        True,
    ),
    ("freq-lengths-huge", ["frequencies", "--lengths", "1e308", "--out", "x.npz"], ["--lengths", "longest"], True),
    ("freq-lengths-nan", ["frequencies", "--lengths", "nan", "--out", "x.npz"], ["--lengths"], False),
    ("freq-profile-without-along", ["frequencies", "--v-max", "3", "--out", "x.npz"], ["--v-max", "--along"], False),
    ("freq-out-dir", ["frequencies", "--out", "adir"], ["--out", "'adir'"], False),
    # 10. reproduce validates everything before creating its folder
    ("reproduce-out-file", ["reproduce", "--out", "existing.npz"], ["--out", "'existing.npz'"], False),
    ("reproduce-dt", ["reproduce", "--dt", "0", "--out", "rep"], ["--dt"], False),
    ("reproduce-n-elements", ["reproduce", "--n-elements", "100000", "--out", "rep"], ["--n-elements"], True),
    ("reproduce-tiny-dt", ["reproduce", "--dt", "1e-9", "--out", "rep"], ["steps"], True),
    ("reproduce-missing-parent", ["reproduce", "--out", "no/rep"], ["--out", "'no'"], False),
    ("config-no-paper", ["config"], ["--paper"], False),
    ("unknown-command", ["bogus"], ["bogus"], False),
]


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """The case folder; reaching a simulation (or any solver) fails the test at once."""
    from jaxhoist import design, reproduce

    def reached(*args, **kwargs):
        raise AssertionError("the command reached the computation: its input was not refused")

    for module, name in (
        (jh, "simulate"),
        (jh, "sweep"),
        (jh, "track_modes"),
        (jh, "natural_frequencies"),
        (reproduce, "reproduce"),
        (design, "max_tolerable_xi"),
        (design, "allocate_tolerances"),
        (design, "basis_responses"),
    ):
        monkeypatch.setattr(module, name, reached)
    make_folder(tmp_path)
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture(scope="module", autouse=True)
def _warm():
    """Import and dispatch the small JAX operations once, so that timings measure the checks."""
    with tempfile.TemporaryDirectory() as d:
        cwd = os.getcwd()
        os.chdir(d)
        try:
            main(
                [
                    "simulate",
                    "--t-end",
                    "1e30",
                    "--j-max",
                    "0.5",
                    "--trip-time",
                    "3",
                    "--brake-deceleration",
                    "2",
                    "--out",
                    "x.npz",
                ]
            )
            main(["simulate", "--t-end", "1e30", "--out", "x.npz"])
            main(["tolerance", "--samples", "90000", "--plot", "p.png", "--out", "x.json"])
        finally:
            os.chdir(cwd)


@pytest.mark.parametrize("argv,words,huge", [c[1:] for c in CLI_CASES], ids=[c[0] for c in CLI_CASES])
def test_cli_refuses_with_one_line_and_writes_nothing(argv, words, huge, folder, capsys):
    before = snapshot(folder)
    t0 = time.perf_counter()
    rc = main(argv)
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("jaxhoist: error: "), err
    assert all(w in lines[0] for w in words), (words, lines[0])
    assert snapshot(folder) == before  # nothing written, no temporary file, victims untouched
    if huge:
        assert elapsed < 1.0, f"{elapsed:.2f} s"


def test_cli_case_count():
    assert len(CLI_CASES) >= 60


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--t-end", "1e30", "--out", "x.npz"],
        ["sweep", "--xi", "0:0.002:99999999999", "--out", "x.npz"],
        ["simulate", "--config", "binary.toml", "--out", "x.npz"],
    ],
    ids=["t-end", "sweep-count", "binary-config"],
)
def test_real_process_prints_exactly_one_line(argv, folder):
    proc = subprocess.run([sys.executable, "-m", "jaxhoist.cli", *argv], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stdout == "" and not (folder / "x.npz").exists()


# --- API: complex input, limits, case files -----------------------------------------------------------------------
TAB_T = np.array([0.0, 1.0, 2.0, 3.0])
API_CASES = [  # id, call, exception, words
    ("params-complex", lambda: jh.HoistParams.paper(Qa=1.746e8 + 1e3j), TypeError, ["Qa", "complex"]),
    ("params-complex-scalar", lambda: jh.HoistParams.paper(m_c=np.complex128(2e4)), TypeError, ["m_c", "complex"]),
    ("deviation-complex", lambda: jh.DriveDeviation(xi=np.array([0, 1e-3 + 1e-3j])), TypeError, ["xi", "complex"]),
    ("trapezoidal-complex", lambda: jh.TrapezoidalProfile(v_max=16 + 1j), TypeError, ["v_max", "complex"]),
    ("s-curve-complex", lambda: jh.SCurveProfile(j_max=0.5j), TypeError, ["j_max", "complex"]),
    ("tabulated-complex", lambda: jh.TabulatedProfile(TAB_T, TAB_T + 30 + 0j), TypeError, ["l", "complex"]),
    (
        "emergency-complex",
        lambda: jh.EmergencyStop(jh.TrapezoidalProfile(), t_trip=3.0, deceleration=2 + 1j),
        TypeError,
        ["deceleration", "complex"],
    ),
    ("constant-complex", lambda: jh.ConstantLength(length=500 + 0j), TypeError, ["length", "complex"]),
    (
        "limits-elements",
        lambda: limits.check_run(P, jh.TrapezoidalProfile(), jh.SolverConfig(n_elements=10**6)),
        ValueError,
        ["n_elements", "1,000"],
    ),
    (
        "limits-steps",
        lambda: limits.check_run(P, jh.TrapezoidalProfile(), jh.SolverConfig(t_end=1e30)),
        ValueError,
        ["t_end", "steps"],
    ),
    (
        "limits-duration",
        lambda: limits.check_run(P, jh.TrapezoidalProfile(v_max=1e-9), jh.SolverConfig()),
        ValueError,
        ["duration", "steps"],
    ),
    (
        "limits-designs",
        lambda: limits.check_run(P, jh.TrapezoidalProfile(), jh.SolverConfig(t_end=1.0), designs=10**9),
        ValueError,
        ["designs", "100,000"],
    ),
    (
        "limits-memory",
        lambda: limits.check_run(P, jh.TrapezoidalProfile(), jh.SolverConfig(), designs=90000),
        ValueError,
        ["memory"],
    ),
    (
        "limits-length",
        lambda: limits.check_run(P, jh.ConstantLength(1e9), jh.SolverConfig()),
        ValueError,
        ["profile.length", "longest rope"],
    ),
    (
        "limits-phase",
        lambda: limits.check_run(P, jh.TrapezoidalProfile(a_max=1e12), jh.SolverConfig()),
        ValueError,
        ["phase"],
    ),
    (
        "limits-iterations",
        lambda: limits.check_run(P, jh.ConstantLength(), jh.SolverConfig(contact_iterations=10**9)),
        ValueError,
        ["contact_iterations"],
    ),
    (
        "limits-labels",
        lambda: limits.check_run(
            P, jh.ConstantLength(), jh.SolverConfig(n_elements=5000), labels={"n_elements": "--n-elements"}
        ),
        ValueError,
        ["--n-elements"],
    ),
    ("casefile-check-int", lambda: casefile.check(5), ValueError, ["table of tables"]),
    (
        "casefile-build-limit",
        lambda: casefile.build(casefile.merge(casefile.paper_case(), {"solver": {"n_elements": 10**19}})),
        ValueError,
        ["n_elements", "limit"],
    ),
    ("casefile-incomplete", lambda: casefile.build({"params": {}}), ValueError, ["incomplete"]),
    ("grid-count", lambda: __import__("jaxhoist.cli.parser", fromlist=["grid"]).grid("0:1:1e99"), Exception, ["1e99"]),
    (
        "simulate-bad-type",
        lambda: jh.simulate(P, jh.TrapezoidalProfile(), "xi", jh.SolverConfig()),
        TypeError,
        ["deviation"],
    ),
]


@pytest.mark.parametrize("call,error,words", [c[1:] for c in API_CASES], ids=[c[0] for c in API_CASES])
def test_api_refuses_naming_the_field(call, error, words):
    t0 = time.perf_counter()
    with pytest.raises(error) as info:
        call()
    message = str(info.value)
    assert "\n" not in message and all(w in message for w in words), message
    assert time.perf_counter() - t0 < 1.0


def test_grid_checks_the_count_before_allocating(monkeypatch):
    from jaxhoist.cli import parser

    def no_alloc(*a, **k):
        raise AssertionError("allocated")

    monkeypatch.setattr(parser.np, "linspace", no_alloc)
    with pytest.raises(Exception, match="100,000"):
        parser.grid("0:0.002:99999999999")


def test_memory_estimate_uses_the_machine(monkeypatch):
    need = limits.run_memory(2, 5, 11201, designs=1000)
    assert 5e9 < need < 5e10  # 1000 full descents: about 7.7 MB each with the copies
    monkeypatch.setattr(limits, "machine_memory", lambda: 4 * 2**30)
    with pytest.raises(limits.LimitError, match=r"3 GiB \(75% of this machine's 4 GiB\)"):
        limits.check_run(P, jh.TrapezoidalProfile(), jh.SolverConfig(), designs=1000)
    monkeypatch.setattr(limits, "machine_memory", lambda: 2**40)
    limits.check_run(P, jh.TrapezoidalProfile(), jh.SolverConfig(), designs=1000)
    assert limits.machine_memory.__module__  # the real one reads os.sysconf and cgroups


# --- 9. unwritable output directory for an unprivileged user; full disk; races ------------------------------------
def _as_nobody(argv, cwd):
    """main(argv) in a forked child that dropped root to 'nobody'; returns (exit code, stderr)."""
    r, w = os.pipe()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # os.fork in a multithreaded (JAX) process: the child runs no JAX code
        pid = os.fork()
    if pid == 0:  # pragma: no cover (child)
        rc = 99
        try:
            os.close(r)
            os.setgroups([])
            os.setgid(65534)
            os.setuid(65534)
            os.chdir(cwd)
            sys.stderr = os.fdopen(w, "w")
            rc = main(argv)
            sys.stderr.flush()
        finally:
            os._exit(rc)
    os.close(w)
    deadline = time.monotonic() + 60
    while (done := os.waitpid(pid, os.WNOHANG))[0] == 0:
        if time.monotonic() > deadline:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            pytest.fail(f"the unprivileged child hung on {argv}")
        time.sleep(0.01)
    with os.fdopen(r) as fh:
        err = fh.read()
    return os.waitstatus_to_exitcode(done[1]), err


def test_read_only_directory_for_an_unprivileged_user():
    if os.geteuid() != 0:
        pytest.skip("runs as root to drop privileges to 'nobody' in a child (unprivileged runs: see test_io)")
    base = Path(tempfile.mkdtemp(prefix="jaxhoist-hostile-"))
    try:
        os.chmod(base, 0o755)
        (base / "ro").mkdir()
        os.chmod(base / "ro", 0o555)
        for argv in (
            ["frequencies", "--out", "ro/f.npz"],
            ["sweep", "--xi", "0:1e-3:2", "--out", "ro/s.npz"],
            ["simulate", "--out", "ro/x.npz"],
            ["reproduce", "--out", "ro/rep"],
        ):
            rc, err = _as_nobody(argv, base)
            lines = err.strip().splitlines()
            assert rc == 2 and len(lines) == 1 and "cannot create files in 'ro'" in lines[0], (argv, err)
        assert os.listdir(base / "ro") == []
    finally:
        shutil.rmtree(base)


@pytest.fixture
def full_disk(tmp_path):
    """A 16 KiB tmpfs, filled up (root); otherwise skipped with the reason (the injected ENOSPC test still runs)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root and mount(8)")
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {proc.stderr.strip()}")
    try:
        with open(mnt / "filler", "wb") as fh:
            fh.write(b"x" * 16384)
    except OSError as e:
        assert e.errno == errno.ENOSPC
    yield mnt
    subprocess.run(["umount", str(mnt)], check=True)


def test_full_disk_one_line_naming_the_path(full_disk, capsys):
    out = full_disk / "f.npz"
    assert main(["frequencies", "--lengths", "30", "--count", "2", "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and f"cannot write '{out}'" in lines[0] and "No space left on device" in lines[0], lines
    assert sorted(os.listdir(full_disk)) == ["filler"]


def test_injected_enospc_one_line_naming_the_path(tmp_path, capsys, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(io.os, "fsync", full)
    out = tmp_path / "f.npz"
    assert main(["frequencies", "--lengths", "30", "--count", "2", "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and f"cannot write '{out}': No space left on device" in lines[0], lines
    assert os.listdir(tmp_path) == []


def test_two_processes_racing_for_one_output(tmp_path):
    out = tmp_path / "f.npz"
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "jaxhoist.cli",
                "frequencies",
                "--lengths",
                length,
                "--count",
                "2",
                "--out",
                str(out),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for length in ("30", "40")
    ]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(rc for rc, _ in results)
    assert codes == [0, 2], results  # one wins; the other is refused at its check or at its atomic placement
    loser = next(err for rc, err in results if rc == 2)
    assert len(loser.strip().splitlines()) == 1 and "exists" in loser and str(out) in loser
    winner = "30" if results[0][0] == 0 else "40"
    assert np.load(out)["length"].tolist() == [float(winner)]
    assert os.listdir(tmp_path) == ["f.npz"]


# --- 4. motion phases shorter than a step: the grid lands on every jump of a(t) -------------------------------------
SHORT = dict(n_elements=2, dt=1e-3, t_end=0.2, record_every=10)


@pytest.mark.slow
def test_sub_step_acceleration_phase_gives_the_correct_motion(tmp_path, capsys):
    # a_max = 1e6 m/s^2: a 16 us acceleration phase inside the first 1 ms step.
    out = tmp_path / "fast.npz"
    argv = ["simulate", "--a-max", "1e6", "--t-end", "0.2", "--n-elements", "2", "--out", str(out), "--quiet"]
    assert main(argv) == 0, capsys.readouterr().err
    d = np.load(out)
    t, length = d["t"], d["length"]
    t1 = 16.0 / 1e6
    np.testing.assert_allclose(length, np.where(t > 0, 30.0 + 16.0 * (t - t1) + 0.5 * 1e6 * t1**2, 30.0), atol=1e-9)
    # The drum pays out 16 m/s at once; the conveyance cannot follow faster than free fall (the ropes go slack):
    # its absolute displacement (l - l0) + u_c is 0.5 g t^2 (the old first-order bug moved it by ~248 m).
    moved = (length - 30.0) + d["conveyance_disp"][:, 0]
    np.testing.assert_allclose(moved[-1], 0.5 * 9.81 * 0.2**2, rtol=0.05)
    static = float(P.static_tension)
    T = d["tension_bottom"]
    assert T.min() > -0.5 * static and T.max() < 1.5 * static, (T.min(), T.max())  # no -314 kN


@pytest.mark.slow
def test_off_grid_jump_matches_a_grid_that_contains_it():
    dev = jh.DriveDeviation.paper()
    off = jh.TrapezoidalProfile(v_max=0.0105, a_max=1.0)  # jump at 10.5 ms: inside a 1 ms step, on a 0.5 ms grid
    on = jh.TrapezoidalProfile(v_max=0.011, a_max=1.0)  # jump at 11 ms: on both grids
    runs = {
        (name, dt): jh.simulate(P, prof, dev, jh.SolverConfig(**{**SHORT, "dt": dt, "record_every": round(0.01 / dt)}))
        for name, prof in (("off", off), ("on", on))
        for dt in (1e-3, 5e-4)
    }

    def gap(name, field):
        a, b = (np.asarray(getattr(runs[(name, dt)], field)) for dt in (1e-3, 5e-4))
        return np.abs(a - b).max()

    # Off the grid the jump is as exact as on it: the 1 ms and 0.5 ms runs agree as closely (second order), far
    # closer than a first-order treatment (u_c differences of order a dt^2 = 1e-6 m).
    assert gap("off", "conveyance_disp") < 1.5 * gap("on", "conveyance_disp") + 1e-9
    assert gap("off", "conveyance_disp") < 2e-7
    assert gap("off", "tension_bottom") < 2e-3 * float(P.static_tension)


# --- 6. gradients at invalid points are NaN, at valid points unchanged ------------------------------------------------
@pytest.mark.slow
def test_gradients_at_invalid_points_are_nan():
    cfg = jh.SolverConfig(**SHORT)

    def f(xi):
        res = jh.simulate(P, jh.TrapezoidalProfile(), jh.DriveDeviation.paper(xi=xi), cfg)
        return metrics.tension_imbalance(res, smooth=True, settle=0.0)

    # Forward mode through the run (a program about a third of reverse mode's to compile); the
    # guard's rule is linear in the tangent, and reverse mode transposes it (checked below on
    # the rule alone; reverse mode through a run equals forward mode, tests/test_gradients.py).
    grad = jax.jit(jax.jacfwd(f))
    assert np.isnan(float(grad(jnp.float64(np.nan))))
    assert np.isnan(float(grad(jnp.float64(1e6))))  # diverged: tensions beyond 1000 x static
    g = float(grad(jnp.float64(1e-3)))
    h = 1e-6
    fd = (float(f(1e-3 + h)) - float(f(1e-3 - h))) / (2 * h)
    assert np.isfinite(g) and abs(g - fd) < 1e-4 * max(1.0, abs(fd)), (g, fd)
    guarded = lambda x: nan_tangent_unless(x**3, x < 1.0)
    assert float(jax.grad(guarded)(0.5)) == 0.75 and np.isnan(float(jax.grad(guarded)(2.0)))


# --- 5. sweeps: diverged designs flagged and reported (exit 3 after writing) ----------------------------------------
@pytest.mark.slow
def test_sweep_reports_diverged_designs(tmp_path, capsys, monkeypatch):
    calls = []
    real = jh.sweep

    def spy(params, profile, devs, cfg, **kw):
        calls.append(np.asarray(devs.xi))
        return real(params, profile, devs, cfg, **kw)

    monkeypatch.setattr(jh, "sweep", spy)
    out = tmp_path / "s.npz"
    rc = main(["sweep", "--xi", "0:1e6:2", "--t-end", "5.01", "--n-elements", "2", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3 and len(err) == 1 and "1 of 2 designs diverged" in err[0], err
    d = np.load(out)
    assert d["status"].tolist() == [0, 1] and np.isfinite(d["tension_imbalance"][0])
    assert calls[0][:, 1].tolist() == [0.0, 1e6]


# --- property tests -------------------------------------------------------------------------------------------------
@pytest.mark.slow
@settings(
    max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(xi=st.floats(0.0, 2e-3), kappa=st.floats(0.0, 2e-3), v_max=st.floats(2.0, 20.0), a_max=st.floats(0.2, 2.0))
def test_any_valid_input_runs_with_finite_output(xi, kappa, v_max, a_max, tmp_path):
    out = tmp_path / f"run-{time.monotonic_ns()}.npz"
    argv = [
        "simulate",
        "--xi",
        repr(xi),
        "--kappa-s",
        repr(kappa),
        "--v-max",
        repr(v_max),
        "--a-max",
        repr(a_max),
        "--t-end",
        "0.2",
        "--n-elements",
        "2",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(argv) == 0
    d = np.load(out)
    for key in ("tension_bottom", "tension_top", "conveyance_disp", "conveyance_acc", "deviation"):
        assert np.isfinite(d[key]).all(), key


BAD_VALUES = st.sampled_from(["nan", "inf", "-inf", "-1", "-1e308", "1e400", "abc", "", "0x10", "1e-400"])
OPTIONS = {  # option -> words, one of which the message must name
    "--dt": ["dt"],
    "--t-end": ["t_end", "t-end"],
    "--v-max": ["v_max", "v-max"],
    "--a-max": ["a_max", "a-max"],
    "--l0": ["l0"],
    "--l-max": ["l_max", "l-max"],
    "--kappa-s": ["kappa_s", "kappa-s"],
    "--xi": ["xi"],
    "--record-dt": ["record-dt"],
    "--j-max": ["j_max", "j-max"],
    "--n-elements": ["n_elements", "n-elements"],
}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option=st.sampled_from(sorted(OPTIONS)), value=BAD_VALUES)
def test_any_invalid_option_exits_2_naming_it(option, value, folder, capsys):
    if option == "--xi" and value in ("-1e-400", "1e-400"):
        value = "nan"  # tiny values are valid radius errors
    if value == "1e-400" and option in ("--kappa-s",):
        value = "-1"
    if value == "1e-400":  # 0 after rounding: not > 0 for the positive fields; 0 for l0 is invalid too
        value = "0" if option != "--xi" else "nan"
    before = snapshot(folder)
    rc = main(["simulate", f"{option}={value}", "--out", "x.npz", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and any(w in err[0] for w in OPTIONS[option]), (option, value, err)
    assert snapshot(folder) == before


@settings(max_examples=60, deadline=None)
@given(data=st.binary(max_size=300) | st.text(max_size=300).map(str.encode))
def test_any_case_file_loads_or_fails_naming_it(data):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "case.toml"
        path.write_bytes(data)
        try:
            case = casefile.load(path)
        except (ValueError, OSError) as exc:
            message = str(exc)
            assert "\n" not in message and "case.toml" in message, message
        else:
            assert isinstance(case, dict)


JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=8), kids, max_size=3),
    max_leaves=10,
)
CASES = st.fixed_dictionaries(
    {
        "case": st.dictionaries(
            st.sampled_from(["params", "profile", "solver", "deviation", "x"]),
            st.dictionaries(
                st.sampled_from(["kind", "n_elements", "rho", "base", "xi", "dt", "n_ropes"]),
                st.integers() | st.text(max_size=4) | st.floats() | JSON,
                max_size=3,
            ),
            max_size=3,
        )
    }
)


@settings(max_examples=40, deadline=None)
@given(meta=JSON | CASES)
@example(meta={"case": {"profile": {"kind": []}}})  # found by hypothesis: an unhashable kind
def test_any_output_meta_gives_a_case_or_fails_naming_the_file(meta):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "run.npz"
        _npz(path, json.dumps(meta))
        try:
            case = casefile.from_npz(path)
            casefile.build(casefile.merge(casefile.paper_case(), case))
        except (ValueError, TypeError, OSError) as exc:
            message = str(exc)
            assert "\n" not in message, message
            names = ("profile", "incomplete", "SolverConfig", "HoistParams", "DriveDeviation", "n_", "dt", "t_end")
            assert "run.npz" in message or any(t in message for t in names), message
