"""Real-time pacing (issue 15 item 5): the Pacer's schedule with a fake clock, and a short paced
run through the CLI (generous bounds: the run never goes faster than the factor; status.json
and the summary report the achieved factor and the largest lag)."""
from __future__ import annotations

import json

import pytest

from cosim_util import fixture_fmus, loop_toml, write  # noqa: F401
from pppauv_cosim.cli import main
from pppauv_cosim.execution.pacing import LAG_WARN, Pacer, summary_line


class FakeClock:
    def __init__(self):
        self.now = 100.0
        self.sleeps = []

    def clock(self):
        return self.now

    def sleep(self, d):
        self.sleeps.append(d)
        self.now += d


def test_pacer_sleeps_to_the_schedule_and_records_the_lag():
    c = FakeClock()
    warned = []
    p = Pacer(2.0, t0=10.0, warn=warned.append, clock=c.clock, sleep=c.sleep)
    p.start()
    c.now += 0.1                       # a step of 1 s simulated took 0.1 s of wall time
    p(11.0)                            # due at +0.5 s: sleeps 0.4 s
    assert c.sleeps == [pytest.approx(0.4)]
    c.now += 1.5                       # the next step took 1.5 s: 1.0 s late (due at +1.0)
    p(12.0)
    assert len(c.sleeps) == 1 and p.max_lag == pytest.approx(1.0) and p.max_lag_t == 12.0
    assert len(warned) == 1 and "cannot keep up with factor 2" in warned[0]
    # late steps do not shift the schedule: fast steps catch up, then it sleeps again
    p(13.0)                            # due at +1.5, now +2.0: 0.5 s late
    p(14.0)                            # due at +2.0: on time, no sleep
    assert len(c.sleeps) == 1
    p(15.0)                            # due at +2.5: sleeps 0.5 s
    assert c.sleeps[-1] == pytest.approx(0.5) and p.max_lag == pytest.approx(1.0)
    rep = p.report()
    assert rep["factor"] == 2.0 and rep["achieved"] == pytest.approx(5.0 / 2.5)
    assert rep["kept_up"] is False and rep["max_lag_s"] == pytest.approx(1.0)
    assert "could not keep up" in summary_line(rep) and len(warned) == 1


def test_pacer_refuses_a_bad_factor():
    with pytest.raises(ValueError):
        Pacer(0.0, 0.0)


def test_real_time_below_zero_is_a_setup_error(tmp_path, capsys, fixture_fmus):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    assert main(["check", str(p), "--set", "simulation.real_time=-1"]) == 2
    err = capsys.readouterr().err
    assert "simulation.real_time: must be >= 0" in err and len(err.strip().splitlines()) == 1


def test_a_paced_run_through_the_cli(tmp_path, capsys, fixture_fmus):
    """1 s simulated at factor 2 (h = 0.1): at least 0.5 s of wall time, whatever the machine
    load; the fixture loop is far faster than 2 x real time, so it keeps up (lag bound generous)."""
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    out_dir = tmp_path / "run"
    rc = main([str(p), "--out", str(out_dir), "--real-time", "2", "--no-postprocess",
               "--in-process"])
    out = capsys.readouterr().out
    assert rc == 0
    st = json.loads((out_dir / "status.json").read_text())
    rt = st["real_time"]
    assert rt["factor"] == 2.0
    assert st["wall_time"] >= 0.5 * 0.95
    assert rt["achieved"] <= 2.0 * 1.02           # never ahead of the schedule
    assert rt["max_lag_s"] < LAG_WARN and rt["kept_up"] and rt["achieved"] > 1.0
    assert "real time: factor 2 requested" in out and "largest lag" in out
    meta = json.loads((out_dir / "metadata.json").read_text())
    assert meta["resolved_scenario"]["simulation"]["real_time"] == 2.0


def test_default_factor_is_one(tmp_path, fixture_fmus):
    from pppauv_cosim.cli import _overrides, _parser

    a = _parser().parse_args(["run", "x.toml", "--real-time"])
    assert _overrides(a) == ["simulation.real_time=1.0"]
    a = _parser().parse_args(["run", "x.toml"])
    assert _overrides(a) == []
