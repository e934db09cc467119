"""formation.mode = "leader_state" and [formation.link] (SPEC §13.1): the expansion into an
AcousticLink and a FollowerReference per follower, their connections, and the setup checks."""
import math
import subprocess
import sys

import pytest

from cosim_util import write
from pppauv_cosim.errors import ScenarioError
from pppauv_cosim.setup.scenario import load_scenario
from pppauv_cosim.fmu_src.pppmath.reference import slot_offset


def sc_of(tmp_path, text="", overrides=None):
    return load_scenario(write(tmp_path, "[formation]\n" + text), overrides)


LS = 'mode = "leader_state"\n'


def test_virtual_mode_is_the_default_and_unchanged(tmp_path):
    sc = sc_of(tmp_path)
    assert sc.formation["mode"] == "virtual" and sc.formation["link"] is None
    assert not any(n.endswith("_link") for n in sc.instances)
    assert "link" not in sc.fmus and "follower_reference" not in sc.fmus


def test_leader_state_expansion(tmp_path):
    sc = sc_of(tmp_path, LS + "[formation.link]\nloss = 0.3\nseed = 4\nblend_time = 0.5\n")
    names = list(sc.instances)
    assert names == ["leader", "leader_ref", "leader_ctrl", "leader_dist",
                     "f1", "f1_link", "f1_ref", "f1_ctrl", "f1_dist",
                     "f2", "f2_link", "f2_ref", "f2_ctrl", "f2_dist"]
    assert sc.fmus["link"] == "builtin:AcousticLink"
    assert sc.fmus["follower_reference"] == "builtin:FollowerReference"
    assert sc.instances["leader_ref"].fmu == "reference"          # the leader keeps its helix
    f1l, f2l = sc.instances["f1_link"], sc.instances["f2_link"]
    assert f1l.fmu == "link" and f1l.parameters["loss"] == 0.3
    assert (f1l.parameters["seed"], f2l.parameters["seed"]) == (4001, 4002)   # per receiver
    assert f1l.parameters["period"] == 2.0 and f1l.parameters["range_delay"] is True
    r2 = sc.instances["f2_ref"]
    assert r2.fmu == "follower_reference" and r2.parameters["blend_time"] == 0.5
    a, b = slot_offset(5.0, math.pi / 4, -1)
    assert (r2.parameters["a"], r2.parameters["b"]) == (a, b)
    pairs = [(x.src, x.dst) for x in sc.by_name]
    assert ("leader", "f1_link") in pairs and ("f1_link", "f1_ref") in pairs
    assert ("f1_ref", "f1_ctrl") in pairs
    assert [(c.src, c.dst) for c in sc.connections if c.dst.startswith("f2_link")] == [
        ("f2.x", "f2_link.rx_x"), ("f2.y", "f2_link.rx_y"), ("f2.z", "f2_link.rx_z")]


def test_native_blocks_and_overrides(tmp_path):
    text = ('[fmus]\nlink = "builtin:NativeAcousticLink"\n'
            'follower_reference = "builtin:NativeFollowerReference"\n[formation]\n' + LS
            + "[formation.reference]\nR0 = 50.0\nR_f = 4.0\n")
    sc = load_scenario(write(tmp_path, text), ["formation.link.period=5",
                                               "formation.link.loss=0"])
    assert sc.fmus["link"] == "builtin:NativeAcousticLink"
    assert sc.instances["f1_link"].parameters["period"] == 5.0
    assert sc.instances["f1_link"].parameters["loss"] == 0.0
    # the helix keys of [formation.reference] reach the FollowerReference, R_f does not
    assert sc.instances["f1_ref"].parameters["R0"] == 50.0
    assert "R_f" not in sc.instances["f1_ref"].parameters


@pytest.mark.parametrize("link, key, words", [
    ("period = 0.001", "formation.link.period", "shorter than the step simulation.step = 0.01 s"),
    ("loss = 1.5", "formation.link.loss", "must be in [0, 1], got 1.5"),
    ("loss = -0.1", "formation.link.loss", "must be in [0, 1]"),
    ("latency = -1.0", "formation.link.latency", "must be >= 0 s"),
    ("period = 1.0\nblend_time = 2.0", "formation.link.blend_time", "must be in [0, period]"),
    ("sound_speed = 0.0", "formation.link.sound_speed", "must be > 0 m/s"),
    ("quantize_angle = -0.1", "formation.link.quantize_angle", "must be >= 0"),
    ("perod = 2.0", "formation.link.perod", "unknown key"),
    ("range_delay = 1", "formation.link.range_delay", "expected true or false"),
])
def test_link_setup_errors(tmp_path, link, key, words):
    with pytest.raises(ScenarioError) as ei:
        sc_of(tmp_path, LS + "[formation.link]\n" + link + "\n")
    msg = str(ei.value)
    assert key in msg and words in msg and "\n" not in msg


def test_mode_choices(tmp_path):
    with pytest.raises(ScenarioError, match="'leader' is not one of 'virtual', 'leader_state'"):
        sc_of(tmp_path, 'mode = "leader"\n')


def test_cli_error_is_one_line_exit_2(tmp_path):
    p = write(tmp_path, "[formation]\n" + LS + "[formation.link]\nloss = 2.0\n")
    r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", "run", str(p), "--stop", "1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "formation.link.loss" in err and "Traceback" not in err


def test_warning_for_a_leader_at_rest_broadcasting_at_once(tmp_path):
    sc = sc_of(tmp_path, LS)
    assert any("formation.link.first_send: the leader starts at rest" in w for w in sc.warnings)
    sc = sc_of(tmp_path, LS + "[formation.link]\nfirst_send = 10.0\n")
    assert not any("first_send" in w for w in sc.warnings)
    sc = sc_of(tmp_path, LS + "leader = { u0 = 0.38 }\n")
    assert not any("first_send" in w for w in sc.warnings)
    assert not any("first_send" in w for w in sc_of(tmp_path).warnings)     # virtual mode
