"""Case files (jaxhoist.casefile): every kind of profile in TOML, nesting, merging, round trips through outputs."""

import json
import tomllib
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import casefile, io
from jaxhoist.cli import main
from jaxhoist.driver import n_records
from jaxhoist.motion import profile_kinds
from jaxhoist.result import Result

TRAP = jh.TrapezoidalProfile(l0=40.0, l_max=900.0, v_max=12.0, a_max=0.8, direction="hoist")
PROFILES = {
    "trapezoidal": TRAP,
    "s-curve": jh.SCurveProfile(l0=35.0, l_max=1200.0, v_max=10.0, a_max=0.9, j_max=0.4, direction="hoist"),
    "tabulated": jh.TabulatedProfile(np.linspace(0.0, 12.0, 7), 30.0 + 0.4 * np.linspace(0.0, 12.0, 7) ** 2),
    "emergency-stop": jh.EmergencyStop(TRAP, t_trip=20.0, deceleration=4.0, delay=0.25),
    "emergency-stop of an s-curve": jh.EmergencyStop(jh.SCurveProfile(), t_trip=30.0, deceleration=6.0),
    "constant": jh.ConstantLength(length=321.0, duration=4.0),
}


def same_motion(a, b):
    assert a.to_dict() == b.to_dict()
    t = jnp.linspace(0.0, float(a.duration) + 1.0, 97)
    for x, y in zip(a.kinematics(t), b.kinematics(t)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def uncommented(text, label):
    """The paper's template with its [profile] table replaced by the alternative ``label``."""
    lines = text.splitlines()
    start = lines.index(f"{casefile.ALTERNATIVE_MARK} {label} ---") + 1
    block = []
    for line in lines[start:]:
        if line.startswith(casefile.ALTERNATIVE_MARK) or not line.startswith("# "):
            break
        block.append(line[2:])
    head, rest = lines[: lines.index("[profile]")], lines[lines.index("[profile]") :]
    tail = rest[next(i for i, line in enumerate(rest) if line == "") :]
    return "\n".join(head + block + tail) + "\n"


def test_paper_template_and_its_commented_alternatives(tmp_path, capsys, monkeypatch):
    assert main(["config", "--paper"]) == 0
    text = capsys.readouterr().out
    paper = tomllib.loads(text)
    assert paper == casefile.paper_case()  # the alternatives are comments only
    for unit in (
        "j_max = 0.5  # [m/s^3]",
        "t_trip = 40.0  # [s]",
        "deceleration = 5.0  # [m/s^2]",
        "delay = 0.3  # [s]",
    ):
        assert f"# {unit}" in text, unit
    (tmp_path / "cases").mkdir()
    (tmp_path / "cases" / "trip.csv").write_text("t,l\n0,30\n1,30.5\n2,32\n3,34.5\n4,38\n")
    monkeypatch.chdir(tmp_path)  # the csv path is relative to the case file, not to the working directory
    for label, expected in casefile.EXAMPLE_PROFILES.items():
        path = Path("cases") / f"{label.replace(' ', '-')}.toml"
        path.write_text(uncommented(text, label))
        case = casefile.load(path)
        kind = expected["kind"]
        assert case["profile"]["kind"] == kind and set(case) == {"params", "profile", "deviation", "solver"}
        _, profile, _, cfg = casefile.build(casefile.merge(casefile.paper_case(), case))
        assert type(profile) is profile_kinds()[kind], label
        assert cfg == jh.SolverConfig(record_every=10)
    assert casefile.load("cases/tabulated-csv.toml")["profile"]["csv"] == "cases/trip.csv"
    # Written out (importing the command line runs no JAX operation): the default profile.
    assert casefile.EXAMPLE_PROFILES["emergency-stop"]["base"] == jh.TrapezoidalProfile().to_dict()


@pytest.mark.parametrize("label", list(PROFILES))
def test_every_kind_round_trips_through_toml_and_output_meta(label, tmp_path):
    profile = PROFILES[label]
    case = {**casefile.paper_case(), "profile": profile.to_dict()}
    path = tmp_path / "case.toml"
    path.write_text(casefile.to_toml(case))
    loaded = casefile.load(path)
    assert loaded == case
    same_motion(casefile.build(loaded)[1], profile)
    if label.startswith("emergency"):
        assert "[profile.base]" in path.read_text()
    # Outputs store the case as JSON meta; --from rebuilds the same profile.
    io.save_npz(tmp_path / "run.npz", {"t": np.zeros(2)}, {"case": case})
    same_motion(casefile.build(casefile.from_npz(tmp_path / "run.npz"))[1], profile)


def test_csv_profiles_relative_paths_and_tv_files(tmp_path):
    t = np.linspace(0.0, 6.0, 13).tolist()
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "tl.csv").write_text("t,l\n" + "".join(f"{a!r},{30 + 0.5 * a * a!r}\n" for a in t))
    (tmp_path / "sub" / "tv.csv").write_text("t, v\n" + "".join(f"{a!r},{a!r}\n" for a in t))
    (tmp_path / "sub" / "a.toml").write_text('[profile]\nkind = "tabulated"\ncsv = "tl.csv"\n')
    (tmp_path / "sub" / "b.toml").write_text('[profile]\nkind = "tabulated"\ncsv = "tv.csv"\nl0 = 30.0  # [m]\n')
    a = casefile.build(casefile.merge(casefile.paper_case(), casefile.load(tmp_path / "sub" / "a.toml")))[1]
    b = casefile.build(casefile.merge(casefile.paper_case(), casefile.load(tmp_path / "sub" / "b.toml")))[1]
    t = np.asarray(t)
    np.testing.assert_allclose(np.asarray(a.l), 30 + 0.5 * t * t, rtol=1e-15)
    np.testing.assert_allclose(np.asarray(b.l), 30 + 0.5 * t * t, rtol=1e-12)  # v = t integrated exactly
    assert a.to_dict()["kind"] == "tabulated" and "csv" not in a.to_dict()  # outputs store the samples


def test_merge_nests_and_switches_kinds():
    stop = PROFILES["emergency-stop"].to_dict()
    base = {**casefile.paper_case(), "profile": stop}
    merged = casefile.merge(base, {"profile": {"delay": 0.5, "base": {"v_max": 9.0}}})
    assert merged["profile"]["delay"] == 0.5 and merged["profile"]["base"]["v_max"] == 9.0
    assert merged["profile"]["base"]["a_max"] == stop["base"]["a_max"] and base["profile"] == stop  # a new dict
    switched = casefile.merge(base, {"profile": {"kind": "constant", "length": 100.0}})
    assert switched["profile"] == {"kind": "constant", "length": 100.0}
    tab = {"profile": {"kind": "tabulated", "t": [0.0, 1.0, 2.0, 3.0], "l": [1.0, 2.0, 3.0, 4.0]}}
    to_csv = casefile.merge(tab, {"profile": {"csv": "x.csv", "l0": 3.0}})["profile"]
    assert to_csv == {"kind": "tabulated", "csv": "x.csv", "l0": 3.0}
    assert casefile.merge({"profile": to_csv}, tab)["profile"] == tab["profile"]


CHECK_CASES = [  # id, case, words in the message
    ("not-a-dict", 5, ["a case must be a table of tables", "int"]),
    ("list", [1], ["table of tables"]),
    ("unknown-table", {"motion": {}}, ["unknown table [motion]"]),
    ("table-not-table", {"params": 5}, ["params must be a table"]),
    ("unknown-kind", {"profile": {"kind": "warp"}}, ["profile.kind = 'warp'", "'s-curve'"]),
    ("kind-key", {"profile": {"kind": "trapezoidal", "j_max": 1.0}}, ["profile.j_max", "'trapezoidal'"]),
    ("direction", {"profile": {"kind": "s-curve", "direction": "up"}}, ["profile.direction = 'up'", "'hoist'"]),
    ("direction-type", {"profile": {"direction": 1}}, ["profile.direction = 1"]),
    ("base-type", {"profile": {"kind": "emergency-stop", "base": 3}}, ["profile.base must be a table"]),
    (
        "nested-key",
        {"profile": {"kind": "emergency-stop", "base": {"kind": "constant", "v_max": 1.0}}},
        ["profile.base.v_max"],
    ),
    ("nested-kind", {"profile": {"kind": "emergency-stop", "base": {"kind": "bad"}}}, ["profile.base.kind"]),
    (
        "too-deep",
        {"profile": json.loads('{"kind": "emergency-stop", "base": ' * 6 + "{}" + "}" * 6)},
        ["deeper than 4"],
    ),
    ("csv-type", {"profile": {"kind": "tabulated", "csv": 3}}, ["profile.csv = 3"]),
    ("t-type", {"profile": {"kind": "tabulated", "t": "0,1"}}, ["profile.t"]),
    ("t-nested", {"profile": {"kind": "tabulated", "t": [[0.0, 1.0]]}}, ["profile.t"]),
    ("t-empty", {"profile": {"kind": "tabulated", "t": []}}, ["profile.t"]),
    ("scalar-list", {"profile": {"kind": "trapezoidal", "v_max": [1.0]}}, ["profile.v_max"]),
    ("bool", {"params": {"rho": True}}, ["params.rho = True"]),
    ("string-number", {"deviation": {"xi": "0.1"}}, ["deviation.xi"]),
    ("solver-string", {"solver": {"slack": 1}}, ["solver.slack"]),
    ("solver-int", {"solver": {"n_elements": 5.0}}, ["solver.n_elements = 5.0"]),
    ("n-elements-limit", {"solver": {"n_elements": 10**19}}, ["solver.n_elements", "limit of 1,000"]),
    ("record-every-limit", {"solver": {"record_every": 10**30}}, ["solver.record_every", "limit"]),
    ("ropes-limit", {"params": {"n_ropes": 100000}}, ["params.n_ropes", "limit of 32"]),
    ("iterations-limit", {"solver": {"contact_iterations": 10**9}}, ["solver.contact_iterations", "limit"]),
]


@pytest.mark.parametrize("case,words", [c[1:] for c in CHECK_CASES], ids=[c[0] for c in CHECK_CASES])
def test_check_names_the_key(case, words):
    with pytest.raises(ValueError) as info:
        casefile.check(case, source="f.toml")
    message = str(info.value)
    assert "\n" not in message and message.startswith("f.toml: ") and all(w in message for w in words), message


BUILD_CASES = [  # id, profile table, words
    ("missing-base", {"kind": "emergency-stop", "t_trip": 1.0, "deceleration": 1.0}, ["profile", "'base'"]),
    (
        "bad-base-value",
        {"kind": "emergency-stop", "t_trip": 1.0, "deceleration": 1.0, "base": {"kind": "constant", "length": -1.0}},
        ["profile.base", "length"],
    ),
    (
        "trip-after-end",
        {"kind": "emergency-stop", "t_trip": 1e9, "deceleration": 1.0, "base": {"kind": "trapezoidal"}},
        ["t_trip"],
    ),
    ("csv-and-lists", {"kind": "tabulated", "csv": "x.csv", "t": [0.0]}, ["either csv or"]),
    ("l0-without-csv", {"kind": "tabulated", "t": [0.0, 1, 2, 3], "l": [1.0, 2, 3, 4], "l0": 2.0}, ["l0 applies"]),
    ("missing-csv", {"kind": "tabulated", "csv": "nothere.csv"}, ["nothere.csv", "does not exist"]),
    ("tabulated-short", {"kind": "tabulated", "t": [0.0, 1.0], "l": [1.0, 2.0]}, ["at least 4"]),
    ("j-max-zero", {"kind": "s-curve", "j_max": 0.0}, ["j_max"]),
    ("length-limit", {"kind": "constant", "length": 1e300, "duration": 1.0}, ["profile.length", "longest rope"]),
]


@pytest.mark.parametrize("profile,words", [c[1:] for c in BUILD_CASES], ids=[c[0] for c in BUILD_CASES])
def test_build_names_the_field(profile, words, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises((ValueError, OSError)) as info:
        casefile.build({**casefile.paper_case(), "profile": profile})
    message = str(info.value)
    assert "\n" not in message and all(w in message for w in words), message


# --- the command line: profile options, meta, --from (a fake simulation: no compilation) ----------------------------
def fake_simulate(params, profile, dev, cfg, progress=False):
    """A Result whose length follows the profile (what the CLI plumbing is about), without simulating."""
    n = n_records(profile, cfg) + 1
    t = np.arange(n) * cfg.dt * cfg.record_every
    k = params.n_ropes
    z = np.zeros((n, k))
    return Result(
        t=t,
        length=np.asarray(profile.kinematics(jnp.asarray(t))[0]),
        tension_bottom=z + 1.0,
        tension_top=z,
        torque_top=z,
        torque_bottom=z,
        conveyance_disp=np.zeros((n, 3)),
        conveyance_acc=np.zeros((n, 3)),
        slack=z > 0,
        mask=z + 1,
        deviation=z,
        constraint_residual=z[:, 0],
        valid=np.ones(n, bool),
    )


OPTION_CASES = [  # id, options, expected profile (to_dict)
    ("default", [], jh.TrapezoidalProfile().to_dict()),
    (
        "hoist",
        ["--direction", "hoist", "--v-max", "12"],
        jh.TrapezoidalProfile(v_max=12.0, direction="hoist").to_dict(),
    ),
    ("s-curve", ["--j-max", "0.3", "--a-max", "0.7"], jh.SCurveProfile(a_max=0.7, j_max=0.3).to_dict()),
    ("csv", ["--profile-csv", "trip.csv"], PROFILES["tabulated"].to_dict()),
    ("csv-tv", ["--profile-csv", "tv.csv", "--l0", "30"], PROFILES["tabulated"].to_dict()),
    (
        "stop",
        [
            "--trip-time",
            "20",
            "--brake-deceleration",
            "4",
            "--brake-delay",
            "0.25",
            "--l0",
            "40",
            "--l-max",
            "900",
            "--v-max",
            "12",
            "--a-max",
            "0.8",
            "--direction",
            "hoist",
        ],
        PROFILES["emergency-stop"].to_dict(),
    ),
    (
        "stop-s-curve",
        ["--j-max", "0.5", "--trip-time", "30", "--brake-deceleration", "6"],
        PROFILES["emergency-stop of an s-curve"].to_dict(),
    ),
    (
        "config-stop-override",
        ["--config", "stop.toml", "--brake-delay", "0.25", "--v-max", "12"],
        PROFILES["emergency-stop"].to_dict(),
    ),
    ("config-constant", ["--config", "const.toml"], PROFILES["constant"].to_dict()),
]


@pytest.mark.parametrize("options,expected", [c[1:] for c in OPTION_CASES], ids=[c[0] for c in OPTION_CASES])
def test_profile_options_meta_and_from(options, expected, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(jh, "simulate", fake_simulate)
    tab = PROFILES["tabulated"]
    t, l = np.asarray(tab.t), np.asarray(tab.l)
    (tmp_path / "trip.csv").write_text("t,l\n" + "".join(f"{a!r},{b!r}\n" for a, b in zip(t.tolist(), l.tolist())))
    (tmp_path / "tv.csv").write_text("t,v\n" + "".join(f"{a!r},{0.8 * a!r}\n" for a in t.tolist()))  # l = 30 + 0.4 t^2
    stop = PROFILES["emergency-stop"].to_dict()
    (tmp_path / "stop.toml").write_text(
        casefile.to_toml({"profile": {**stop, "delay": 0.0, "base": {**stop["base"], "v_max": 16.0}}})
    )
    (tmp_path / "const.toml").write_text(casefile.to_toml({"profile": PROFILES["constant"].to_dict()}))
    assert main(["simulate", *options, "--t-end", "2", "--out", "a.npz", "--quiet"]) == 0, capsys.readouterr().err
    got = io.load_npz_meta(tmp_path / "a.npz")["case"]["profile"]
    if expected["kind"] == "tabulated" and "tv" in options[1]:
        np.testing.assert_allclose(got["l"], expected["l"], rtol=1e-12)
    else:
        assert got == expected
    assert main(["simulate", "--from", "a.npz", "--out", "b.npz", "--quiet"]) == 0
    assert io.load_npz_meta(tmp_path / "b.npz")["case"]["profile"] == got
    np.testing.assert_array_equal(np.load(tmp_path / "a.npz")["length"], np.load(tmp_path / "b.npz")["length"])


def test_frequencies_along_any_profile(tmp_path, capsys):
    out = tmp_path / "f.npz"
    argv = [
        "frequencies",
        "--along",
        "--points",
        "5",
        "--count",
        "4",
        "--n-elements",
        "2",
        "--trip-time",
        "10",
        "--brake-deceleration",
        "2",
        "--out",
        str(out),
    ]
    assert main(argv) == 0, capsys.readouterr().err
    d = np.load(out)
    stop = jh.EmergencyStop(jh.TrapezoidalProfile(), t_trip=10.0, deceleration=2.0)
    np.testing.assert_allclose(d["t"], np.linspace(0.0, float(stop.duration), 5))
    np.testing.assert_allclose(d["length"], np.asarray(stop.kinematics(jnp.asarray(d["t"]))[0]))
    assert d["freq_hz"].shape == (5, 4) and d["kind"].shape == (5, 4) and np.all(np.diff(d["freq_hz"], axis=1) >= 0)
    meta = json.loads(str(d["meta"]))
    assert meta["profile"] == stop.to_dict() and meta["n_elements"] == 2
    frozen = np.asarray(jh.natural_frequencies(jh.HoistParams.paper(), float(d["length"][2]), 2, count=4))
    np.testing.assert_allclose(d["freq_hz"][2], frozen, rtol=1e-10)
