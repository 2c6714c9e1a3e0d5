"""The progress line: its estimate of the time left and its rewriting of one line."""

import io

import pytest

from jaxhoist import progress
from jaxhoist.progress import COMPILING, Progress


class Clock:
    """A settable ``time.perf_counter`` [s]."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    monkeypatch.setattr(progress.time, "perf_counter", c)
    return c


def _lines(out: io.StringIO) -> list[str]:
    return out.getvalue().split("\r")[1:]


def test_the_estimate_leaves_out_the_time_before_the_first_update(clock):
    out = io.StringIO()
    with Progress("simulating", 100, stream=out) as bar:
        bar.phase(COMPILING)
        clock.now += 9.0  # compiling and the first 10 %
        bar.update(10)
        clock.now += 2.0  # 20 % more at 10 %/s: 70 % left take 7 s
        bar.update(30, "t = 3 s")
        clock.now += 7.0
        bar.update(100)
    first, second, third, last = _lines(out)
    assert first.startswith(f"simulating: {COMPILING}  elapsed    0.0 s")
    assert "10.0%" in second and "eta" not in second  # no rate yet: the first part compiled
    assert "30.0%  t = 3 s  elapsed   11.0 s  eta    7.0 s" in third
    assert "100.0%" in last and "eta" not in last and last.endswith("\n")
    # Each line covers the longer one before it (a rewritten line leaves nothing behind).
    widths = [len(line.rstrip("\n")) for line in (first, second, third, last)]
    assert widths == sorted(widths) and widths[0] > len("simulating:  10.0%  elapsed    9.0 s")


def test_a_shorter_line_is_padded_over_a_longer_one(clock):
    out = io.StringIO()
    bar = Progress("sweep", 4, stream=out)
    bar.phase("0/4 designs, " + COMPILING)
    bar.update(4, "4/4 designs")
    long, short = _lines(out)
    assert len(short) == len(long) and short.rstrip().endswith("elapsed    0.0 s")


def test_a_disabled_line_prints_nothing(clock):
    out = io.StringIO()
    with Progress("simulating", 10, enabled=False, stream=out) as bar:
        bar.phase(COMPILING)
        bar.update(5)
    assert out.getvalue() == ""
