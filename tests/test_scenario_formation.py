"""[formation] expansion into instances, by-name connections and vehicles."""
import math

import numpy as np
import pytest

from cosim_util import write
from pppauv_cosim.errors import ScenarioError
from pppauv_cosim.setup.scenario import load_scenario


def sc_of(tmp_path, text="", overrides=None):
    return load_scenario(write(tmp_path, "[formation]\n" + text), overrides)


def test_expansion_names_fmus_and_connections(tmp_path):
    sc = sc_of(tmp_path)
    names = list(sc.instances)
    expect = []
    for v in ("leader", "f1", "f2"):
        expect += [v, f"{v}_ref", f"{v}_ctrl", f"{v}_dist"]
    assert names == expect
    assert sc.fmus == {"plant": "builtin:AuvPlant", "controller": "builtin:PPController",
                       "reference": "builtin:FormationReference",
                       "disturbance": "builtin:OceanDisturbance"}
    assert [(b.src, b.dst) for b in sc.by_name[:4]] == [
        ("leader_ref", "leader_ctrl"), ("leader", "leader_ctrl"), ("leader_ctrl", "leader"),
        ("leader_dist", "leader")]
    assert [v.as_dict() for v in sc.vehicles][1] == {
        "name": "f1", "plant": "f1", "controller": "f1_ctrl", "reference": "f1_ref",
        "disturbance": "f1_dist"}


def test_reference_disturbance_and_current(tmp_path):
    sc = sc_of(tmp_path, "R_f = 4.0\ncurrent_speed = 0.2\ndisturbance = 'paper61'\n")
    ref = {n: sc.instances[f"{n}_ref"].parameters for n in ("leader", "f1", "f2")}
    assert [ref[n]["side"] for n in ref] == [0, 1, -1]
    assert all(r["R_f"] == 4.0 and r["beta_f"] == pytest.approx(math.pi / 4) for r in ref.values())
    assert sc.instances["f2"].start == {"current_speed": 0.2,
                                        "current_direction": 0.5235987755982988}
    assert sc.instances["f1_dist"].parameters == {"profile": "paper61"}
    assert sc.instances["f1_ref"].param_keys["side"] == "formation.sides[0]"


def test_draw_is_seeded_and_inside_the_ranges(tmp_path):
    a = sc_of(tmp_path)
    b = sc_of(tmp_path)
    c = sc_of(tmp_path, overrides=["simulation.seed=7"])
    pa = [a.instances[f].parameters for f in ("f1", "f2")]
    assert pa == [b.instances[f].parameters for f in ("f1", "f2")]
    assert pa != [c.instances[f].parameters for f in ("f1", "f2")]
    rng = np.random.default_rng(1)
    lo_hi = {"x": (55, 65), "y": (-10, 10), "z": (-1, 0), "theta": (0, 0.3), "psi": (0, 3.14159),
             "u": (0, 0.5)}
    for p in pa:
        for s, (lo, hi) in lo_hi.items():
            assert p[s + "0"] == rng.uniform(lo, hi)     # documented draw order
            assert lo <= p[s + "0"] <= hi
    leader = a.instances["leader"].parameters
    assert leader == {"x0": 60.0, "y0": 0.0, "z0": 0.0, "theta0": 0.0, "psi0": math.pi / 2}
    assert a.formation["drawn_initial_states"]["f1"] == pa[0]


def test_common_tables_and_explicit_instance_overrides(tmp_path):
    text = """
        followers = 1
        controller = { gamma_o = 4.0, law = "ftsmc" }
        plant = { B = 299.0 }
        leader = { x0 = 52.0, psi0 = 0.5 }
        [instances.leader_ctrl]
        parameters = { law = "ntsmc" }
        [instances.f1]
        parameters = { x0 = 58.0 }
        rate = 2
        [instances.extra]
        fmu = "plant"
    """
    sc = load_scenario(write(tmp_path, "[formation]\n" + "\n".join(
        l.strip() for l in text.splitlines())))
    assert sc.instances["leader_ctrl"].parameters == {"gamma_o": 4.0, "law": "ntsmc"}
    assert sc.instances["f1_ctrl"].parameters == {"gamma_o": 4.0, "law": "ftsmc"}
    assert sc.instances["leader"].parameters == {"B": 299.0, "x0": 52.0, "psi0": 0.5}
    assert sc.instances["f1"].parameters["x0"] == 58.0 and sc.instances["f1"].rate == 2
    assert sc.instances["f1"].param_keys["x0"] == "instances.f1.parameters.x0"
    assert sc.instances["leader_ctrl"].param_keys["gamma_o"] == "formation.controller.gamma_o"
    assert "extra" in sc.instances


def test_sides_per_follower_values_and_zero_followers(tmp_path):
    sc = sc_of(tmp_path, "followers = 3\nsides = [-1, -1, 1]\nR_f = [5.0, 6.0, 7.0]\n")
    assert [sc.instances[f"f{i}_ref"].parameters["side"] for i in (1, 2, 3)] == [-1, -1, 1]
    assert [sc.instances[f"f{i}_ref"].parameters["R_f"] for i in (1, 2, 3)] == [5.0, 6.0, 7.0]
    sc = sc_of(tmp_path, "followers = 0\n")
    assert list(sc.instances) == ["leader", "leader_ref", "leader_ctrl", "leader_dist"]


@pytest.mark.parametrize("text,key,what", [
    ("sides = [1]\n", "formation.sides", "has 1 entries for 2 followers"),
    ("sides = [1, 2]\n", "formation.sides[1]", "must be +1 or -1"),
    ("R_f = [1.0]\n", "formation.R_f", "has 1 entries"),
    ("R_f = -1.0\n", "formation.R_f", "must be >= 0"),
    ("followers = -1\n", "formation.followers", "must be >= 0"),
    ("controller = 3\n", "formation.controller", "expected a table"),
])
def test_formation_errors(tmp_path, text, key, what):
    with pytest.raises(ScenarioError) as ei:
        sc_of(tmp_path, text)
    assert f": {key}: " in str(ei.value) and what in str(ei.value)


def test_formation_against_the_real_fmus(tmp_path, fmus):
    """The expanded formation passes the setup checks with the built-in FMUs."""
    from pppauv_cosim.setup.system import build_system

    system = build_system(sc_of(tmp_path, "followers = 2\n", ["simulation.stop=1"]))
    assert len(system.instances) == 12
    # ref->ctrl 15, plant->ctrl 10, ctrl->plant 5, dist->plant 5 per vehicle
    assert len(system.connections) == 3 * 35
    o = system.order
    assert o[:6] == ["leader_ref", "leader_dist", "f1_ref", "f1_dist", "f2_ref", "f2_dist"]
    for v in ("leader", "f1", "f2"):
        assert o.index(f"{v}_ref") < o.index(f"{v}_ctrl") < o.index(v)
        assert o.index(f"{v}_dist") < o.index(v)
    assert system.cycle_breaks == []
    # ARCHITECTURE.md timing: only ctrl -> plant (tau) is read after its source stepped
    late = {(c.src, c.dst) for c in system.connections if not c.snapshot}
    assert late == {(f"{v}_ctrl", v) for v in ("leader", "f1", "f2")}
    assert [v.name for v in system.vehicles] == ["leader", "f1", "f2"]
    assert system.instances["f1_dist"].value("profile") == "paper63"
    assert not [w for w in system.warnings if "unconnected" in w]


def test_vehicles_are_inferred_without_a_formation(tmp_path, fmus):
    """One AUV wired by hand: the vehicle comes from the controller -> plant tau links."""
    from pppauv_cosim.setup.system import build_system

    p = write(tmp_path, """
        [simulation]
        stop = 1.0
        [fmus]
        plant = "builtin:AuvPlant"
        controller = "builtin:PPController"
        reference = "builtin:FormationReference"
        disturbance = "builtin:OceanDisturbance"
        [instances.auv]
        fmu = "plant"
        parameters = { x0 = 60.0, psi0 = 1.5707963267948966 }
        start = { current_speed = 0.2, current_direction = 0.5235987755982988 }
        [instances.ref]
        fmu = "reference"
        [instances.ctrl]
        fmu = "controller"
        [instances.dist]
        fmu = "disturbance"
        [[connect_by_name]]
        from = "ref"
        to = "ctrl"
        [[connect_by_name]]
        from = "auv"
        to = "ctrl"
        [[connect_by_name]]
        from = "ctrl"
        to = "auv"
        [[connect_by_name]]
        from = "dist"
        to = "auv"
    """)
    system = build_system(load_scenario(p))
    assert [v.as_dict() for v in system.vehicles] == [
        {"name": "auv", "plant": "auv", "controller": "ctrl", "reference": "ref",
         "disturbance": "dist"}]
    assert system.order == ["ref", "dist", "ctrl", "auv"]
