"""The equal-effort study (pppauv_cosim.campaigns.fair, scenarios/fair_comparison.toml): the
bisection on the comparison laws' gain scales, with a synthetic effort and with short runs."""
from __future__ import annotations

from pathlib import Path

import pytest

from pppauv_cosim.campaigns import fair

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios" / "fair_comparison.toml"


class _Fake:
    """Effort of law L in channel c = base[L][c] * scale**p[L]; PP-IFTSMC's = 1; FTSMC fails
    above a scale of 20."""

    def __init__(self):
        self.ctrl = {"pp_iftsmc": ("pp_ctrl", "pp"), "aftsmc": ("a_ctrl", "a"),
                     "ftsmc": ("f_ctrl", "f"), "ntsmc": ("n_ctrl", "n")}
        self.base = {"aftsmc": 0.5, "ftsmc": 1.6, "ntsmc": 2.0}
        self.power = {"aftsmc": 1.0, "ftsmc": 0.5, "ntsmc": 2.0}
        self.runs = []

    def run(self, scales):
        self.runs.append(scales)
        if scales["ftsmc"] > 20.0:
            raise fair.RunFailed("ftsmc", "f (Plant): diverged")
        rows, win = {}, {}
        for c in fair.CHANNELS:
            k = 1.0 + fair.CHANNELS.index(c)          # a different answer per channel
            rows[("pp", c)] = win[("pp", c)] = {"max_abs_U": 1.0, "settling_time": 1.0}
            for law, (_, v) in self.ctrl.items():
                if law == "pp_iftsmc":
                    continue
                u = self.base[law] * k * scales[law] ** self.power[law]
                rows[(v, c)] = win[(v, c)] = {"max_abs_U": u, "settling_time": 1.0}
        return rows, win


def test_bisection_finds_each_laws_scale_per_channel():
    st = _Fake()
    res = fair.bisect(st, "max_abs_U", tol=1e-3, max_iter=60, log=lambda m: None, bracket=1e-5)
    for law in fair.GAINS:
        for i, c in enumerate(fair.CHANNELS):
            b = res["best"][(law, c)]
            exact = (1.0 / (st.base[law] * (1.0 + i))) ** (1.0 / st.power[law])
            assert 1.0 - 1e-3 < b["value"] <= 1.0 + 1e-3, (law, c)      # at most PP's (1 + tol)
            assert b["scale"] == pytest.approx(exact, rel=3e-3) and b["matched"], (law, c)
    assert res["at1"][("ntsmc", "x")] == pytest.approx(2.0)


def test_a_flat_effort_gives_the_largest_scale_before_it_rises():
    """After the transient every law's U is −U_d: the effort is flat in the scale up to where
    the law's own transient starts to show; the answer is that edge, not any flat point."""
    st = _Fake()
    real = st.run

    def run(scales):
        rows, win = real(scales)
        for (v, c), r in win.items():
            if v != "pp":
                law = next(k for k, (_, x) in st.ctrl.items() if x == v)
                r["max_abs_U"] = max(1.0, scales[law] / 3.0)      # rises from s = 3 on
        return rows, win

    st.run = run
    res = fair.bisect(st, "max_abs_U", tol=1e-3, max_iter=60, log=lambda m: None, bracket=1e-4)
    for law in fair.GAINS:
        assert res["best"][(law, "y")]["scale"] == pytest.approx(3.003, rel=1e-3)


def test_a_failing_scale_bounds_the_bracket():
    st = _Fake()
    st.base["ftsmc"] = 0.001                 # needs scale 1e6 (power 0.5): beyond the failures
    res = fair.bisect(st, "max_abs_U", tol=1e-3, max_iter=12, log=lambda m: None)
    b = res["best"][("ftsmc", "x")]
    assert b["scale"] <= 20.0 and b["err"] > 0.5 and not b["matched"]   # never a failed run
    assert any(r["ftsmc"] > 20.0 for r in st.runs)     # the ×4 widening went past a failure
    assert res["best"][("aftsmc", "x")]["matched"]                        # the others go on


def test_study_runs_the_scenario(fmus, tmp_path):
    st = fair.Study(SCEN, tmp_path, ["simulation.stop=4.0"], skip=1.0)
    assert set(st.ctrl) == {"pp_iftsmc", "aftsmc", "ftsmc", "ntsmc"}
    res = fair.bisect(st, "max_abs_U", tol=0.05, max_iter=1, log=lambda m: None)
    pp = res["pp"]["x"]
    assert res["target"]["x"] > 0 and pp["max_abs_U"] >= res["target"]["x"]   # t = 0 included
    text = fair.markdown({"peak": res}, 1.0)
    assert "| FTSMC |" in text and "(its own) | 1 | 1 |" in text
    fair.figure({"peak": res}, tmp_path / "fair.png")
    assert (tmp_path / "fair.png").stat().st_size > 0
