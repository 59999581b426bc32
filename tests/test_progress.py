"""The progress bar: lines fit 80 columns, the rate and ETA are measured from the first update on
(start-up and kernel compilation before it do not count), and a restarted run's ETA counts the
steps left, not the steps the first run took."""

import io

import pytest

from pntwrks_warp import progress as P


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    monkeypatch.setattr(P.time, "perf_counter", c)
    return c


def eta_seconds(line):
    m, s = line.split("ETA ")[1].split()[0].split(":")[-2:]
    return 60 * int(m) + int(s)


def test_eta_is_measured_after_the_start_up(clock):
    bar = P.Progress(1000, 1.0, stream=io.StringIO(), columns=80)
    clock.now = 30.0  # the first step took 30 s: compilation
    bar.update(1, 0.001)
    assert "ETA --:--" in bar.line(1, 0.001)  # no rate yet, rather than 30 s x 999
    clock.now = 31.0
    line = bar.line(101, 0.101)  # then 100 steps/s
    assert "100 steps/s" in line and eta_seconds(line) == 9


def test_a_restarted_run_counts_its_own_steps(clock):
    bar = P.Progress(1000, 1.0, stream=io.StringIO(), start=900, columns=80)
    clock.now = 5.0
    bar.update(901, 0.901)
    clock.now = 6.0
    line = bar.line(951, 0.951)  # 50 steps/s from the restart on
    assert "50 steps/s" in line and eta_seconds(line) == 1 and " 95.1% 951/1000" in line


@pytest.mark.parametrize("total,t_end", [(8000, 2.0), (123_456_789, 1.2345e-5), (1, 1e300)])
def test_lines_fit_80_columns(clock, total, t_end):
    bar = P.Progress(total, t_end, stream=io.StringIO(), columns=80)
    bar.update(1, t_end / 7)
    clock.now = 0.5
    for step in (1, total // 3, total):
        line = bar.line(step, t_end * step / total)
        assert len(line) < 80 and "ETA" in line
