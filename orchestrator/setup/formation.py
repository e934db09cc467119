"""Setup: the ``[formation]`` section expanded into vehicles -- the leader and N followers, each a
plant, a controller, a reference and a disturbance instance with their connections (SPEC §2; the
slot pattern and separation checks are in :mod:`.formation_slots`).

``formation.mode = "leader_state"`` (SPEC §13.1): every follower gets an AcousticLink
``<f>_link`` (inputs: the leader plant's state by name, the follower's position for the range
delay) and a FollowerReference ``<f>_ref`` (the link's packet by name) in place of its
FormationReference; ``[formation.link]`` sets the link (:data:`LINK_KEYS`) and the blend.  The
follower i's loss draws are seeded with ``1000·link.seed + i``.

May import: errors, setup.specs, setup.formation_slots; numpy.
"""
from __future__ import annotations


from .specs import BUILTIN_PREFIX, STATE_NAMES, ByNameSpec, ConnectionSpec, InstanceSpec, VehicleSpec

FORMATION_BUILTINS = {"plant_fmu": "AuvPlant", "controller_fmu": "PPController",
                      "reference_fmu": "FormationReference",
                      "disturbance_fmu": "OceanDisturbance"}
#: the blocks of leader_state mode (SPEC §13.1, FMU-CONTRACT §7)
LINK_BUILTINS = {"link_fmu": "AcousticLink", "follower_reference_fmu": "FollowerReference"}
#: [formation.link] keys that are AcousticLink parameters (blend_time goes to FollowerReference)
LINK_KEYS = ("period", "latency", "range_delay", "sound_speed", "loss", "first_send",
             "quantize_position", "quantize_angle")
#: the helix parameters a FollowerReference takes from [formation.reference]
HELIX_KEYS = ("R0", "period", "climb", "x_c", "y_c", "z_0")


def follower_names(n: int) -> list[str]:
    return [f"f{i}" for i in range(1, n + 1)]


def check_link(ctx, link: dict, h: float) -> None:
    """Setup checks of ``[formation.link]`` (SPEC §13.1), one-line ScenarioErrors."""
    k = "formation.link."
    if link["period"] < h * (1.0 - 1e-9):
        raise ctx.err(k + "period", f"{link['period']:g} s is shorter than the step "
                      f"simulation.step = {h:g} s (a packet is sent at a communication point)",
                      f"give period >= {h:g} s (period = step is the ideal link)")
    if link["latency"] < 0:
        raise ctx.err(k + "latency", f"must be >= 0 s, got {link['latency']:g}")
    if not 0.0 <= link["loss"] <= 1.0:
        raise ctx.err(k + "loss", f"must be in [0, 1], got {link['loss']:g}",
                      "give the probability that a packet is lost, e.g. loss = 0.2")
    if link["sound_speed"] <= 0:
        raise ctx.err(k + "sound_speed", f"must be > 0 m/s, got {link['sound_speed']:g}",
                      "sound_speed = 1500 (sea water)")
    for q in ("quantize_position", "quantize_angle"):
        if link[q] < 0:
            raise ctx.err(k + q, f"must be >= 0 (0 = no quantization), got {link[q]:g}")
    if link["first_send"] < 0:
        raise ctx.err(k + "first_send", f"must be >= 0 s, got {link['first_send']:g}")
    if not 0.0 <= link["blend_time"] <= link["period"]:
        raise ctx.err(k + "blend_time", f"{link['blend_time']:g} s must be in [0, period] = "
                      f"[0, {link['period']:g}] s (SPEC §13.1)",
                      "give blend_time <= period (0 switches to a new packet at once)")
    if link["seed"] < 0 or link["seed"] > 2_000_000:
        raise ctx.err(k + "seed", f"must be in [0, 2000000], got {link['seed']}",
                      "follower i draws with 1000*seed + i (an FMI Integer)")


#: a first broadcast this soon after the start of a leader starting at rest draws a warning
AT_REST_WINDOW = 5.0


def link_warnings(file: str, f: dict, start: float) -> list:
    """Setup warnings of leader_state mode (one line each): a leader that starts at rest and
    broadcasts at once gives the followers a slot at rest (docs/acoustic-link.md, Limits)."""
    if f.get("mode") != "leader_state" or not f.get("link"):
        return []
    leader = dict(f.get("plant") or {}, **(f.get("leader") or {}))
    u0 = float(leader.get("u0", 0.0) or 0.0)
    first = float(f["link"]["first_send"])
    if u0 == 0.0 and first < start + AT_REST_WINDOW:
        return [f"{file}: formation.link.first_send: the leader starts at rest (u0 = 0) and "
                f"broadcasts at t = {first:g} s: a packet of a leader at rest puts the followers' "
                "slots at rest, where their desired pitch is singular (docs/acoustic-link.md); "
                "broadcast once it is underway, e.g. first_send = 10"]
    return []


def _expand_formation(ctx, f: dict, fmus: dict, seed: int, h: float = 0.01,
                      connections: list | None = None):
    import numpy as np

    n = f["followers"]
    if n < 0:
        raise ctx.err("formation.followers", f"must be >= 0, got {n}")
    if n > 1000:
        raise ctx.err("formation.followers", f"{n} followers is more than 1000",
                      "use fewer followers")
    sides = f["sides"]
    if sides is None:
        sides = [1 if i % 2 == 0 else -1 for i in range(n)]
        f["sides"] = sides
    if len(sides) != n:
        raise ctx.err("formation.sides", f"has {len(sides)} entries for {n} followers",
                      "give one side (+1 or -1) per follower")
    for i, s in enumerate(sides):
        if s not in (1, -1):
            raise ctx.err(f"formation.sides[{i}]", f"must be +1 or -1, got {s}")

    def per_follower(name):
        v = f[name]
        if isinstance(v, list):
            if len(v) != n:
                raise ctx.err(f"formation.{name}", f"has {len(v)} entries for {n} followers",
                              "give one value or one per follower")
            return list(v)
        return [v] * n

    R_f = per_follower("R_f")
    beta_f = per_follower("beta_f")
    for i, r in enumerate(R_f):
        if r < 0:
            raise ctx.err("formation.R_f", f"must be >= 0, got {r}")
    if f["min_separation"] < 0:
        raise ctx.err("formation.min_separation", f"must be >= 0 m, got {f['min_separation']}")
    patterned = not isinstance(f["R_f"], list) and not isinstance(f["beta_f"], list)
    if patterned and n:     # one R_f, beta_f: the default slot pattern (formation_slots)
        from .formation_slots import pattern_slots
        slots = pattern_slots(R_f[0], beta_f[0], sides, f["pattern"])
        R_f = [x[0] for x in slots]
        beta_f = [x[1] for x in slots]

    leader_state = f.get("mode", "virtual") == "leader_state"
    if f.get("link") is not None:
        check_link(ctx, f["link"], h)
    # FMU entries: add built-ins for missing names
    builtins = dict(FORMATION_BUILTINS, **(LINK_BUILTINS if leader_state else {}))
    for role, builtin in builtins.items():
        name = f[role]
        if name not in fmus:
            fmus[name] = BUILTIN_PREFIX + builtin

    rng = np.random.default_rng(seed)
    ranges = f["initial_ranges"]
    draws = []
    for _ in range(n):
        d = {}
        for s in STATE_NAMES:
            if s in ranges:
                lo, hi = ranges[s]
                d[s + "0"] = float(rng.uniform(lo, hi))
        draws.append(d)
    f["drawn_initial_states"] = {fn: d for fn, d in zip(follower_names(n), draws)}

    instances: dict[str, InstanceSpec] = {}
    by_name: list[ByNameSpec] = []
    vehicles: list[VehicleSpec] = []
    common = {"plant": f["plant"] or {}, "controller": f["controller"] or {},
              "reference": f["reference"] or {}, "disturbance_params": f["disturbance_params"] or {}}

    def inst(name, role_fmu, params: dict, param_keys: dict, start=None, start_keys=None):
        spec = InstanceSpec(name=name, fmu=f[role_fmu], rate=1, key="formation",
                            parameters=dict(params), param_keys=dict(param_keys),
                            start=dict(start or {}), start_keys=dict(start_keys or {}))
        instances[name] = spec
        return spec

    def with_common(role, own: dict, own_key: str):
        params, keys = {}, {}
        for k, v in common[role].items():
            params[k] = v
            keys[k] = f"formation.{role}.{k}"
        for k, v in own.items():
            params[k] = v
            keys[k] = own_key.format(k=k)
        return params, keys

    vnames = ["leader"] + follower_names(n)
    for i, V in enumerate(vnames):
        if i == 0:
            own, okey = dict(f["leader"] or {}), "formation.leader.{k}"
            side = 0
            rf = f["R_f"] if not isinstance(f["R_f"], list) else (R_f[0] if n else 0.0)
            bf = f["beta_f"] if not isinstance(f["beta_f"], list) else (beta_f[0] if n else 0.0)
        else:
            own, okey = draws[i - 1], "formation.initial_ranges (drawn {k})"
            side, rf, bf = sides[i - 1], R_f[i - 1], beta_f[i - 1]
        p, pk = with_common("plant", own, okey)
        inst(V, "plant_fmu", p, pk,
             start={"current_speed": f["current_speed"],
                    "current_direction": f["current_direction"]},
             start_keys={"current_speed": "formation.current_speed",
                         "current_direction": "formation.current_direction"})
        if i > 0 and leader_state:
            _link_blocks(f, i, V, side, rf, bf, inst, common, by_name, connections)
        else:
            p, pk = with_common("reference", {"R_f": rf, "beta_f": bf, "side": side},
                                "formation.{k}")
            if i == 0:
                pk["side"] = "formation (leader side = 0)"
            else:
                pk["side"] = f"formation.sides[{i - 1}]"
                if isinstance(f["R_f"], list):
                    pk["R_f"] = f"formation.R_f[{i - 1}]"
                if isinstance(f["beta_f"], list):
                    pk["beta_f"] = f"formation.beta_f[{i - 1}]"
            inst(f"{V}_ref", "reference_fmu", p, pk)
        p, pk = with_common("controller", {}, "")
        c = inst(f"{V}_ctrl", "controller_fmu", p, pk)
        if f["nominal_from_plant"]:
            c.options["nominal_from_plant"] = True
            c.option_keys["nominal_from_plant"] = "formation.nominal_from_plant"
        if f["plant_scale"]:
            instances[V].options["plant_scale"] = dict(f["plant_scale"])
            instances[V].option_keys["plant_scale"] = "formation.plant_scale"
        p, pk = with_common("disturbance_params", {"profile": f["disturbance"]},
                            "formation.disturbance")
        inst(f"{V}_dist", "disturbance_fmu", p, pk)
        for a, b in ((f"{V}_ref", f"{V}_ctrl"), (V, f"{V}_ctrl"), (f"{V}_ctrl", V),
                     (f"{V}_dist", V)):
            by_name.append(ByNameSpec(src=a, dst=b, key=f"formation ({a} -> {b})"))
        vehicles.append(VehicleSpec(name=V, plant=V, controller=f"{V}_ctrl",
                                    reference=f"{V}_ref", disturbance=f"{V}_dist"))
    return instances, by_name, vehicles


def _link_blocks(f, i, V, side, rf, bf, inst, common, by_name, connections):
    """The AcousticLink and FollowerReference of follower ``V`` (the i-th) and their links."""
    from pppauv_cosim.fmu_src.pppmath.reference import slot_offset

    link = f["link"]
    p = {k: link[k] for k in LINK_KEYS}
    pk = {k: f"formation.link.{k}" for k in LINK_KEYS}
    p["seed"] = 1000 * link["seed"] + i
    pk["seed"] = "formation.link.seed"
    inst(f"{V}_link", "link_fmu", p, pk)
    a, b = slot_offset(rf, bf, side)
    p = {k: v for k, v in common["reference"].items() if k in HELIX_KEYS}
    pk = {k: f"formation.reference.{k}" for k in p}
    p.update(a=a, b=b, blend_time=link["blend_time"])
    pk.update(a=f"formation.R_f/beta_f/sides[{i - 1}]", b=f"formation.R_f/beta_f/sides[{i - 1}]",
              blend_time="formation.link.blend_time")
    inst(f"{V}_ref", "follower_reference_fmu", p, pk)
    by_name.append(ByNameSpec(src="leader", dst=f"{V}_link", key=f"formation (leader -> {V}_link)"))
    by_name.append(ByNameSpec(src=f"{V}_link", dst=f"{V}_ref",
                              key=f"formation ({V}_link -> {V}_ref)"))
    if connections is not None:
        for c in ("x", "y", "z"):
            connections.append(ConnectionSpec(src=f"{V}.{c}", dst=f"{V}_link.rx_{c}",
                                              key=f"formation ({V}.{c} -> {V}_link.rx_{c})"))
