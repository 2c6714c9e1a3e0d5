"""The options of every ``jaxhoist`` command (argparse), with one-line usage errors."""
from __future__ import annotations

import argparse
import sys

import numpy as np

from ..elements import FORMULATIONS

RESULT_KEYS = ("t", "length", "tension_bottom", "tension_top", "torque_top", "torque_bottom",
               "conveyance_disp", "conveyance_acc", "slack", "deviation")


class UsageError(Exception):
    """A command-line usage error (exit code 2, one line)."""


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors raise :class:`UsageError` instead of exiting."""

    def error(self, message):  # one line, exit code 2, no usage dump
        raise UsageError(message)


def float_list(text):
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def grid(text):
    """start:stop:count -> numpy grid (count >= 1); a single number is a one-point grid."""
    parts = text.split(":")
    try:
        if len(parts) == 1:
            return np.array([float(parts[0])])
        if len(parts) == 3:
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n >= 1:
                return np.linspace(a, b, n)
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"expected start:stop:count (count >= 1 integer) or a number, got {text!r}")


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="jaxhoist", description="Simulate parallel multi-rope hoists (Cao et al. 2017).")
    sub = p.add_subparsers(dest="command", parser_class=Parser)
    sub.required = True

    s = sub.add_parser("simulate", help="simulate one descent and write an .npz")
    s.add_argument("--config", default=None, help="case file (TOML, see 'jaxhoist config --paper')")
    s.add_argument("--from", dest="from_run", default=None, help="repeat the run recorded in an output .npz")
    s.add_argument("--xi", type=float, default=None, help="radius-error coefficient of rope 2 [-] (paper: 0.001)")
    s.add_argument("--kappa-s", type=float, default=None, help="out-of-roundness kappa_s [-] (paper: 0.001)")
    s.add_argument("--n-elements", type=int, default=None, help="elements per rope (default 5)")
    s.add_argument("--dt", type=float, default=None, help="time step [s] (default 1e-3)")
    s.add_argument("--t-end", type=float, default=None, help="simulated time [s] (default: whole descent)")
    s.add_argument("--record-dt", type=float, default=None, help="recording interval [s] (default 0.01)")
    s.add_argument("--v-max", type=float, default=None, help="cruise speed [m/s] (default 16)")
    s.add_argument("--a-max", type=float, default=None, help="acceleration [m/s^2] (default 1)")
    s.add_argument("--l0", type=float, default=None, help="initial rope length [m] (default 30)")
    s.add_argument("--l-max", type=float, default=None, help="final rope length [m] (default 1566)")
    s.add_argument("--slack", choices=("hard", "smooth", "off"), default=None, help="slack model (default hard)")
    s.add_argument("--formulation", choices=FORMULATIONS, default=None,
                   help="element matrices: the paper's Appendix or the consistent weak form (default paper)")
    s.add_argument("--integrator", choices=("newmark", "generalized_alpha"), default=None,
                   help="time integrator (default newmark: average acceleration)")
    s.add_argument("--rho-inf", type=float, default=None,
                   help="generalized_alpha spectral radius at infinity in [0, 1] (default 1 = no dissipation)")
    s.add_argument("--record", choices=("point", "mean"), default=None,
                   help="samples: the state at each recorded step, or the mean over each interval (default point)")
    s.add_argument("--timing", action="store_true",
                   help="print where the time per step goes (assembly, KKT solve, step, recording) and the run's "
                        "compile time and steps/s; --out is then optional")
    s.add_argument("--out", default=None, help="output .npz file (required unless --timing)")
    s.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    s.add_argument("--quiet", action="store_true", help="no progress line")

    cf = sub.add_parser("config", help="print a case file template")
    cf.add_argument("--paper", action="store_true", required=True, help="the paper's case (Table 1, xi = 0.001)")

    r = sub.add_parser("reproduce", help="the paper's Figures 4-8, cases.npz and summary.json")
    r.add_argument("--out", default="figures", help="output directory (default figures/)")
    r.add_argument("--n-elements", type=int, default=5, help="elements per rope (default 5)")
    r.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 1e-3)")
    r.add_argument("--formulation", choices=FORMULATIONS, default="paper",
                   help="element matrices: the paper's Appendix or the consistent weak form (default paper)")
    r.add_argument("--overwrite", action="store_true", help="replace existing output files")
    r.add_argument("--quiet", action="store_true", help="no progress line")

    w = sub.add_parser("sweep", help="batch sweep over drum deviations, metrics per point")
    w.add_argument("--xi", type=grid, default=None, help="radius-error grid start:stop:count (rope 2)")
    w.add_argument("--kappa-s", type=grid, default=None, help="out-of-roundness grid start:stop:count")
    w.add_argument("--n-elements", type=int, default=5, help="elements per rope (default 5)")
    w.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 1e-3)")
    w.add_argument("--t-end", type=float, default=None, help="simulated time [s] (default: whole descent)")
    w.add_argument("--slack", choices=("hard", "smooth", "off"), default="hard", help="slack model (default hard)")
    w.add_argument("--chunk-size", type=int, default=32, help="designs per compiled batch (default 32)")
    w.add_argument("--out", required=True, help="output .npz file")
    w.add_argument("--plot", default=None, help="also plot each metric against the swept parameter (PNG)")
    w.add_argument("--overwrite", action="store_true", help="replace existing output files")
    w.add_argument("--quiet", action="store_true", help="no progress line")

    tl = sub.add_parser("tolerance", help="drum tolerance design for a tension-imbalance limit")
    tl.add_argument("--limit", type=float, default=0.10, help="allowed peak imbalance (default 0.10 = 10%%)")
    tl.add_argument("--samples", type=int, default=64, help="drum samples in the design (default 64)")
    tl.add_argument("--verify", type=int, default=16, help="fresh drums re-simulated to verify (default 16)")
    tl.add_argument("--c-xi", type=float, default=1.0, help="cost weight of the radius tolerance (default 1)")
    tl.add_argument("--c-kappa", type=float, default=1.0, help="cost weight of the roundness tolerance (default 1)")
    tl.add_argument("--t-end", type=float, default=None, help="simulated time [s] (default: whole descent)")
    tl.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 1e-3)")
    tl.add_argument("--out", required=True, help="output .json file")
    tl.add_argument("--plot", default=None, help="also plot the design (PNG)")
    tl.add_argument("--overwrite", action="store_true", help="replace existing output files")
    tl.add_argument("--quiet", action="store_true", help="no progress line")

    f = sub.add_parser("frequencies", help="natural frequencies of the frozen system")
    f.add_argument("--lengths", type=float_list, default=[30.0, 500.0, 1566.0], help="rope lengths [m], comma-separated")
    f.add_argument("--n-elements", type=int, default=5, help="elements per rope (default 5)")
    f.add_argument("--count", type=int, default=8, help="lowest frequencies to keep (default 8)")
    f.add_argument("--out", required=True, help="output .npz file")
    f.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    return p




def record_every(record_dt: float, dt: float) -> int:
    """Steps per recorded sample for a recording interval ``record_dt`` [s] and step ``dt`` [s]."""
    ratio = record_dt / dt
    if not (record_dt > 0 and dt > 0 and ratio < 1e15):  # also catches NaN and inf
        raise ValueError(f"--record-dt = {record_dt:g} s must be a positive whole multiple of --dt = {dt:g} s")
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(f"--record-dt = {record_dt:g} s must be a positive whole multiple of --dt = {dt:g} s")
    return n
