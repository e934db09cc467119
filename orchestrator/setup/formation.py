"""Setup: the ``[formation]`` section expanded into vehicles -- the leader and N followers, each a
plant, a controller, a reference and a disturbance instance with their connections (SPEC §2; the
slot pattern and separation checks are in :mod:`.formation_slots`).

May import: errors, setup.specs, setup.formation_slots; numpy.
"""
from __future__ import annotations


from .specs import BUILTIN_PREFIX, STATE_NAMES, ByNameSpec, InstanceSpec, VehicleSpec

FORMATION_BUILTINS = {"plant_fmu": "AuvPlant", "controller_fmu": "PPController",
                      "reference_fmu": "FormationReference",
                      "disturbance_fmu": "OceanDisturbance"}


def follower_names(n: int) -> list[str]:
    return [f"f{i}" for i in range(1, n + 1)]


def _expand_formation(ctx, f: dict, fmus: dict, seed: int):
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

    # FMU entries: add built-ins for missing names
    for role, builtin in FORMATION_BUILTINS.items():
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
