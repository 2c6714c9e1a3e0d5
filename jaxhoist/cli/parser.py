"""The options of every ``jaxhoist`` command (argparse), with one-line usage errors."""

from __future__ import annotations

import argparse

import numpy as np

from .. import limits
from ..elements import FORMULATIONS
from ..motion import DIRECTIONS
from ..result import Result

#: Fields of a run written by ``jaxhoist simulate`` when the run has them (an equaliser's strokes).
OPTIONAL_RESULT_KEYS = ("equaliser_stroke",)
#: The fields of a run always written by ``jaxhoist simulate`` (every other `jaxhoist.Result` field).
RESULT_KEYS = tuple(name for name in Result._fields if name not in OPTIONAL_RESULT_KEYS)
#: Output formats of ``jaxhoist simulate``.
FORMATS = ("npz", "csv", "netcdf")

#: Field -> option, so that errors about a field name the option that sets it.
LABELS = {
    "n_elements": "--n-elements",
    "dt": "--dt",
    "t_end": "--t-end",
    "record_every": "--record-dt",
    "l0": "--l0",
    "l_max": "--l-max",
    "v_max": "--v-max",
    "a_max": "--a-max",
    "j_max": "--j-max",
    "t_trip": "--trip-time",
    "deceleration": "--brake-deceleration",
    "delay": "--brake-delay",
    "designs": "the grids",
}

EXIT_CODES = (
    "exit codes: 0 success; 2 a usage, input or file error (one line on stderr naming the option, field or "
    "path; nothing written); 3 a diverged simulation"
)


class UsageError(Exception):
    """A command-line usage error (exit code 2, one line)."""


class DivergedDesigns(FloatingPointError):
    """Some designs of a sweep diverged; the output was written with their status (exit code 3)."""


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors raise `UsageError` instead of exiting."""

    def error(self, message):  # one line, exit code 2, no usage dump
        raise UsageError(message)


def float_list(text: str) -> list[float]:
    """Comma-separated numbers (at most ``limits.MAX_DESIGNS``)."""
    items = [x for x in text.split(",") if x.strip()]
    if len(items) > limits.MAX_DESIGNS:
        raise argparse.ArgumentTypeError(f"{len(items)} values exceed the limit of {limits.MAX_DESIGNS:,}")
    try:
        return [float(x) for x in items]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def grid(text: str) -> np.ndarray:
    """``start:stop:count`` -> NumPy grid (1 <= count <= ``limits.MAX_DESIGNS``, finite ends); a number is one point.

    The count is checked before anything is allocated.
    """
    parts = text.split(":")
    try:
        values = [float(parts[0])] if len(parts) == 1 else [float(parts[0]), float(parts[1])]
        n = 1 if len(parts) == 1 else int(parts[2]) if len(parts) == 3 else 0
    except ValueError:
        n, values = 0, []
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected start:stop:count (count >= 1 integer) or a number, got {text!r}")
    if n > limits.MAX_DESIGNS:
        raise argparse.ArgumentTypeError(
            f"count {n:,} in {text!r} exceeds the limit of {limits.MAX_DESIGNS:,} designs (jaxhoist.limits)"
        )
    if not all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"start and stop of {text!r} must be finite numbers")
    return np.linspace(values[0], values[-1], n)


def add_case_options(s: argparse.ArgumentParser, from_run: bool = False) -> None:
    """``--config`` (and ``--from``): the case a command starts from."""
    s.add_argument(
        "--config",
        default=None,
        help="case file (TOML, see 'jaxhoist config --paper'); options given on the command line override it",
    )
    if from_run:
        s.add_argument("--from", dest="from_run", default=None, help="repeat the run recorded in an output .npz")


def add_profile_options(s: argparse.ArgumentParser) -> None:
    """The motion profile options (see `jaxhoist.cli.cases.profile_from_args`)."""
    g = s.add_argument_group("motion profile (default: the paper's trapezoidal descent, or the case file's)")
    g.add_argument(
        "--l0",
        type=float,
        default=None,
        help="shallow rope length [m] (default 30); with --profile-csv: the length at t = 0 of a t,v file",
    )
    g.add_argument("--l-max", type=float, default=None, help="deep rope length [m] (default 1566)")
    g.add_argument("--v-max", type=float, default=None, help="cruise speed [m/s] (default 16)")
    g.add_argument("--a-max", type=float, default=None, help="acceleration [m/s^2] (default 1)")
    g.add_argument(
        "--direction", choices=DIRECTIONS, default=None, help="lower (l0 -> l-max, the default) or hoist (l-max -> l0)"
    )
    g.add_argument(
        "--j-max",
        type=float,
        default=None,
        help="jerk limit [m/s^3]: switches the trapezoidal profile to the jerk-limited s-curve",
    )
    g.add_argument(
        "--profile-csv",
        default=None,
        metavar="FILE",
        help="a logged trip: CSV with the header t,l (time [s], length [m]) or t,v (speed [m/s], "
        "with --l0), interpolated by a cubic spline",
    )
    g.add_argument(
        "--trip-time",
        type=float,
        default=None,
        help="emergency stop: trip time [s]; with --brake-deceleration it wraps the profile in an emergency stop",
    )
    g.add_argument(
        "--brake-deceleration", type=float, default=None, help="emergency stop: braking deceleration [m/s^2], > 0"
    )
    g.add_argument("--brake-delay", type=float, default=None, help="emergency stop: brake dead time [s] (default 0)")


def add_output_options(s: argparse.ArgumentParser, what: str, required: bool = True, plot: bool = False) -> None:
    """``--out`` (``--plot``), ``--overwrite`` and ``--quiet``."""
    s.add_argument("--out", required=required, default=None, help=what)
    if plot:
        s.add_argument("--plot", default=None, help="also write a figure (format from the suffix: .png, .pdf, .svg)")
    s.add_argument("--overwrite", action="store_true", help="replace existing output files")
    s.add_argument("--quiet", action="store_true", help="no progress line")


def add_cores_option(s: argparse.ArgumentParser) -> None:
    """``--cores``: the CPU devices (one per core) that the command's sweeps shard over."""
    s.add_argument(
        "--cores",
        type=int,
        default=None,
        help="CPU cores the sweeps run on, one JAX CPU device each (default: every core this process may use; "
        "ignored on a GPU)",
    )


def add_cache_option(s: argparse.ArgumentParser) -> None:
    """``--cache-dir``: keep the compiled programs for later commands (`jaxhoist.compilation.use_cache`)."""
    s.add_argument(
        "--cache-dir",
        default=None,
        metavar="DIR",
        help="keep the compiled programs in DIR (JAX's persistent compilation cache, created at the first one): "
        "a later command of the same configuration loads them instead of compiling (a full-descent simulate "
        "12 s -> 6 s). Name a directory only you can write to. Default: none (or $JAX_COMPILATION_CACHE_DIR)",
    )


def add_equaliser_options(s: argparse.ArgumentParser) -> None:
    """``--equaliser-stroke``, ``--equaliser-damping``, ``--equaliser-area`` (a tension equaliser)."""
    g = s.add_argument_group("tension equaliser (default: none, rigid attachments; or the case file's [equaliser])")
    g.add_argument(
        "--equaliser-stroke",
        type=float,
        default=None,
        help="add a tension equaliser: cylinder half-stroke [m] (end stops at +-stroke)",
    )
    g.add_argument(
        "--equaliser-damping",
        type=float,
        default=None,
        help="equaliser damping on each cylinder's velocity [N s/m] (default 1e5)",
    )
    g.add_argument(
        "--equaliser-area",
        type=float_list,
        default=None,
        help="equaliser piston area [m^2], one value or one per rope, comma-separated (default 0.01)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The ``jaxhoist`` parser with its six subcommands."""
    p = Parser(prog="jaxhoist", description="Simulate parallel multi-rope hoists (Cao et al. 2017).", epilog=EXIT_CODES)
    sub = p.add_subparsers(dest="command", parser_class=Parser)
    sub.required = True

    s = sub.add_parser("simulate", help="simulate one trip and write an .npz", epilog=EXIT_CODES)
    add_case_options(s, from_run=True)
    s.add_argument("--xi", type=float, default=None, help="radius-error coefficient of rope 2 [-] (paper: 0.001)")
    s.add_argument("--kappa-s", type=float, default=None, help="out-of-roundness kappa_s [-] (paper: 0.001)")
    s.add_argument("--n-elements", type=int, default=None, help="elements per rope (default 5)")
    s.add_argument("--dt", type=float, default=None, help="time step [s] (default 1e-3)")
    s.add_argument("--t-end", type=float, default=None, help="simulated time [s] (default: the whole profile)")
    s.add_argument("--record-dt", type=float, default=None, help="recording interval [s] (default 0.01)")
    s.add_argument("--slack", choices=("hard", "smooth", "off"), default=None, help="slack model (default hard)")
    s.add_argument(
        "--formulation",
        choices=FORMULATIONS,
        default=None,
        help="element matrices: the paper's Appendix or the consistent weak form (default paper)",
    )
    s.add_argument(
        "--integrator",
        choices=("newmark", "generalized_alpha"),
        default=None,
        help="time integrator (default newmark: average acceleration)",
    )
    s.add_argument(
        "--rho-inf",
        type=float,
        default=None,
        help="generalized_alpha spectral radius at infinity in [0, 1] (default 1 = no dissipation)",
    )
    s.add_argument(
        "--record",
        choices=("point", "mean"),
        default=None,
        help="samples: the state at each recorded step, or the mean over each interval (default point)",
    )
    s.add_argument(
        "--timing",
        action="store_true",
        help="print where the time per step goes (assembly, KKT solve, step, recording) and the run's "
        "compile time and steps/s; --out is then optional",
    )
    add_profile_options(s)
    add_equaliser_options(s)
    s.add_argument(
        "--format",
        choices=FORMATS,
        default="npz",
        help="npz (every field and the case as meta, default), csv (one row per sample, units in the "
        "header) or netcdf (labelled dims time and rope, units and the case as attributes; needs "
        "the xarray extra)",
    )
    add_output_options(s, "output file (required unless --timing)", required=False)
    add_cache_option(s)

    cf = sub.add_parser("config", help="print a case file template")
    cf.add_argument(
        "--paper",
        action="store_true",
        required=True,
        help="the paper's case (Table 1, xi = 0.001), with the other profiles as commented examples",
    )

    r = sub.add_parser("reproduce", help="the paper's Figures 4-8, cases.npz and summary.json", epilog=EXIT_CODES)
    r.add_argument("--n-elements", type=int, default=5, help="elements per rope (default 5)")
    r.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 1e-3)")
    r.add_argument(
        "--formulation",
        choices=FORMULATIONS,
        default="paper",
        help="element matrices: the paper's Appendix or the consistent weak form (default paper)",
    )
    add_output_options(r, "output directory (default figures/)", required=False)
    add_cache_option(r)
    r.set_defaults(out="figures")

    w = sub.add_parser(
        "sweep",
        help="batch sweep over drum deviations, metrics per point",
        epilog="A diverged design does not stop the sweep: its status is 1 in the output (0: valid) and "
        "the command exits 3 after writing. " + EXIT_CODES,
    )
    add_case_options(w)
    w.add_argument("--xi", type=grid, default=None, help="radius-error grid start:stop:count (rope 2)")
    w.add_argument("--kappa-s", type=grid, default=None, help="out-of-roundness grid start:stop:count")
    w.add_argument("--n-elements", type=int, default=None, help="elements per rope (default 5)")
    w.add_argument("--dt", type=float, default=None, help="time step [s] (default 1e-3)")
    w.add_argument("--t-end", type=float, default=None, help="simulated time [s], > 5 s (default: the whole profile)")
    w.add_argument("--slack", choices=("hard", "smooth", "off"), default=None, help="slack model (default hard)")
    w.add_argument(
        "--chunk-size", type=int, default=None, help="designs per compiled batch (default 32 per core or GPU)"
    )
    add_cores_option(w)
    add_profile_options(w)
    add_equaliser_options(w)
    add_output_options(w, "output .npz file (metrics and the status of each design)", plot=True)
    add_cache_option(w)

    tl = sub.add_parser("tolerance", help="drum tolerance design for a tension-imbalance limit", epilog=EXIT_CODES)
    add_case_options(tl)
    tl.add_argument("--limit", type=float, default=0.10, help="allowed peak imbalance (default 0.10 = 10%%)")
    tl.add_argument("--samples", type=int, default=64, help="drum samples in the design (default 64)")
    tl.add_argument("--verify", type=int, default=16, help="fresh drums re-simulated to verify (default 16)")
    tl.add_argument("--c-xi", type=float, default=1.0, help="cost weight of the radius tolerance (default 1)")
    tl.add_argument("--c-kappa", type=float, default=1.0, help="cost weight of the roundness tolerance (default 1)")
    tl.add_argument("--t-end", type=float, default=None, help="simulated time [s], > 5 s (default: the whole profile)")
    tl.add_argument("--dt", type=float, default=None, help="time step [s] (default 1e-3)")
    add_cores_option(tl)
    add_profile_options(tl)
    add_equaliser_options(tl)
    add_output_options(tl, "output .json file", plot=True)
    add_cache_option(tl)

    f = sub.add_parser("frequencies", help="natural frequencies of the frozen system", epilog=EXIT_CODES)
    add_case_options(f)
    f.add_argument(
        "--lengths", type=float_list, default=None, help="rope lengths [m], comma-separated (default 30,500,1566)"
    )
    f.add_argument(
        "--along",
        action="store_true",
        help="instead: the frequencies along the travel of the profile (any kind; the profile options "
        "and --config apply), at --points times; writes t, length, freq_hz and kind",
    )
    f.add_argument("--points", type=int, default=101, help="with --along: times from 0 to the end (default 101)")
    f.add_argument("--n-elements", type=int, default=None, help="elements per rope (default 5)")
    f.add_argument("--count", type=int, default=8, help="lowest frequencies to keep (default 8)")
    add_profile_options(f)
    add_output_options(f, "output .npz file")
    from .reporting import add_report_parser  # here: reporting imports this module

    add_report_parser(sub)
    return p


def record_every(record_dt: float, dt: float) -> int:
    """Steps per recorded sample.

    Args:
        record_dt: recording interval [s] (``--record-dt``).
        dt: time step [s].

    Returns:
        ``record_dt / dt`` as an integer in ``[1, limits.MAX_STEPS]``.

    Raises:
        ValueError: not a positive whole multiple (NaN and infinity included), naming ``--record-dt``.
    """
    ratio = record_dt / dt
    if not (record_dt > 0 and dt > 0 and ratio <= limits.MAX_STEPS):  # also catches NaN and inf
        raise ValueError(
            f"--record-dt = {record_dt:g} s must be a positive whole multiple of --dt = {dt:g} s, "
            f"at most {limits.MAX_STEPS:,} steps"
        )
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(f"--record-dt = {record_dt:g} s must be a positive whole multiple of --dt = {dt:g} s")
    return n
