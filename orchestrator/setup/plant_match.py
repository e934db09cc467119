"""Setup checks of the plant a controller's inverse model assumes (SPEC §1, §12.2).

PPController's ``inverse_model = "full"`` computes τ from the exact inverse of its nominal model
(the ``nom_*`` parameters, REMUS 100 by default): τ = M ν̇_des + C(ν)ν + D(ν)ν + g(η). Every term of
that model that the real plant lacks or has with another coefficient is injected into the loop
(for example the nominal quadratic cross-flow drag Y_v|v| = −1310 kg/m acts as *negative* damping
on a plant with linear damping only: the loop diverges within a fraction of a second).
``inverse_model = "inertia"`` (τ = M_nom ν̇_des) leaves everything but the inertia to the observer.

At setup, for every controller with an ``inverse_model`` parameter and its plant (the instance
its ``tau_*`` outputs drive):

* a **warning** naming the option when the controller uses "full" and the plant is not
  AuvPlant/NativeAuvPlant, or the plant exposes coefficients (parameters named as REMUS100) that
  differ from the controller's ``nom_*``;
* ``nominal_from_plant = true`` (``[instances.CTRL]`` or ``[formation]``) copies the plant's own
  coefficient values into the controller's ``nom_*`` (an error if the plant exposes none, or a
  ``nom_*`` is also set by hand);
* ``plant_scale = {group = factor}`` (``[instances.PLANT]`` or ``[formation]``) multiplies the
  plant's coefficient groups (:data:`GROUPS`) by the factor (0 removes the terms), for robustness
  studies (scenarios/robustness_campaign.toml).

Values come from the scenario, else the FMU's modelDescription start values.
"""
from __future__ import annotations

import math

__all__ = ["GROUPS", "TWIN_MODELS", "apply_plant_match"]

#: plants whose model is the controller's nominal model structure (SPEC §1, FMU-CONTRACT §5)
TWIN_MODELS = ("AuvPlant", "NativeAuvPlant")

#: coefficient groups of the REMUS 100 model (Prestero 2001; pppmath.vehicle.REMUS100)
GROUPS = {
    # rigid body: weight (m = W/g) with the buoyancy (so W/B stays), pitch and yaw inertia
    "mass": ("W", "B", "Iy", "Iz"),
    # added mass, its off-diagonal terms and the added-mass Coriolis cross terms
    "added_mass": ("X_udot", "Y_vdot", "Z_wdot", "M_qdot", "N_rdot", "Y_rdot", "N_vdot", "Z_qdot",
                   "M_wdot", "X_wq", "X_qq", "X_vr", "X_rr"),
    # quadratic damping
    "damping": ("X_uu", "Y_vv", "Y_rr", "Z_ww", "Z_qq", "M_ww", "M_qq", "N_vv", "N_rr"),
    # body and fin lift, added mass and lift
    "lift": ("Y_uv", "Z_uw", "M_uw", "N_uv", "Y_ur", "Z_uq", "M_uq", "N_ur"),
    # restoring moment arms (centre of gravity / buoyancy); W - B stays with "mass"
    "restoring": ("z_G", "z_B"),
}
TAU = ("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N")


def _coefficient_names():
    from pppauv_cosim.fmu_src.pppmath.vehicle import REMUS100
    return tuple(REMUS100)


def _plant_of(system, ctrl: str) -> str | None:
    for c in system.connections:
        if c.src == ctrl and c.src_var.name in TAU:
            return c.dst
    return None


def _fmt(x) -> str:
    return f"{x:.6g}"


def _set(system, inst, name: str, value, key: str) -> None:
    """Set (or replace) a parameter of a built Instance and mirror it in the scenario spec."""
    Setting = system.setting_type
    var = inst.fmu.variables[name]
    value = float(value)
    for bound, bad in ((var.min, lambda b: value < b), (var.max, lambda b: value > b)):
        if bound is not None and bad(bound):
            raise system.error(key, f"{name} = {value:g} of '{inst.name}' is outside the declared "
                               f"[{var.min}, {var.max}] of {inst.model_name}",
                               "use a factor that keeps it inside")
    inst.parameters = [s for s in inst.parameters if s.var.name != name]
    inst.parameters.append(Setting(var, float(value), key))
    spec = system.scenario.instances.get(inst.name)
    if spec is not None:
        spec.parameters[name] = float(value)
        spec.param_keys[name] = key


def _apply_scale(system, inst, scale: dict, key: str) -> None:
    for g, k in scale.items():
        if g not in GROUPS:
            from ..errors import did_you_mean
            raise system.error(f"{key}.{g}", "unknown coefficient group",
                               did_you_mean(g, GROUPS) or "groups: " + ", ".join(GROUPS))
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) or k < 0:
            raise system.error(f"{key}.{g}", f"must be a finite factor >= 0, got {k!r}",
                               "write e.g. damping = 0.5 (0 = the terms are missing)")
        if g == "mass" and k == 0:
            raise system.error(f"{key}.mass", "a plant without mass has no dynamics",
                               "give a factor > 0")
        missing = [n for n in GROUPS[g] if n not in inst.fmu.variables]
        if missing:
            raise system.error(f"{key}.{g}", f"plant '{inst.name}' ({inst.model_name}) has no "
                               f"parameter {', '.join(missing[:4])}",
                               "plant_scale needs a plant with the REMUS 100 coefficient names")
        for n in GROUPS[g]:
            _set(system, inst, n, float(inst.value(n)) * float(k) + 0.0, f"{key}.{g} ({n})")


def apply_plant_match(system) -> None:
    """The checks and options of the module doc, on a built system (before the feasibility
    checks). Raises ScenarioError; appends warnings to ``system.warnings``."""
    names = _coefficient_names()
    # plant_scale first: nominal_from_plant then copies the scaled values
    for inst in system.instances.values():
        spec = system.scenario.instances.get(inst.name)
        opts = spec.options if spec is not None else {}
        if opts.get("plant_scale"):
            _apply_scale(system, inst, opts["plant_scale"], spec.option_keys["plant_scale"])
    unlike: dict = {}     # plant model -> [controller]
    differ: dict = {}     # (first 4 differing names) -> [controller]
    for inst in system.instances.values():
        if "inverse_model" not in inst.fmu.variables:
            continue
        spec = system.scenario.instances.get(inst.name)
        opts = spec.options if spec is not None else {}
        plant_name = _plant_of(system, inst.name)
        if opts.get("nominal_from_plant"):
            okey = spec.option_keys["nominal_from_plant"]
            if plant_name is None:
                raise system.error(okey, f"controller '{inst.name}' drives no plant (no tau_* "
                                   "connection)", "connect its tau_* outputs or remove the option")
            plant = system.instances[plant_name]
            common = [n for n in names if n in plant.fmu.variables
                      and f"nom_{n}" in inst.fmu.variables]
            if not common:
                raise system.error(okey, f"plant '{plant_name}' ({plant.model_name}) exposes none of "
                                   "the coefficients of the nominal model (W, B, Iy, ..., "
                                   "FMU-CONTRACT §5)", f"set the nom_* of '{inst.name}' by hand, or "
                                   "inverse_model = \"inertia\" (SPEC §12.2)")
            for n in common:
                k = inst.setting_key(f"nom_{n}")
                if k is not None:
                    raise system.error(k, f"nom_{n} is set while {okey} = true copies it from "
                                       f"plant '{plant_name}'", "remove one of the two")
                _set(system, inst, f"nom_{n}", plant.value(n),
                     f"{okey} (from {plant_name}.{n})")
            if len(common) < len(names):
                system.warn(f"{system.file}: {okey}: plant '{plant_name}' ({plant.model_name}) "
                            f"exposes {len(common)} of the {len(names)} nominal coefficients "
                            f"({', '.join(common[:6])}{', ...' if len(common) > 6 else ''}); the "
                            "other nom_* stay REMUS 100 (check that its coefficients follow "
                            "FMU-CONTRACT §5's names, units and signs)")
        if inst.value("inverse_model") != "full" or plant_name is None:
            continue
        plant = system.instances[plant_name]
        if plant.model_name not in TWIN_MODELS:
            unlike.setdefault(plant.model_name, []).append(inst)
            continue
        diff = []
        for n in names:
            if n in plant.fmu.variables and f"nom_{n}" in inst.fmu.variables:
                a, b = float(plant.value(n)), float(inst.value(f"nom_{n}"))
                if a != b:
                    diff.append(f"{n} {_fmt(b)} vs {_fmt(a)}")
        if diff:
            differ.setdefault(tuple(diff[:4]) + (len(diff),), []).append(inst)

    def fix_key(inst):
        return ("formation.controller" if inst.key == "formation"
                else f"{inst.key}.parameters")

    def opt_key(inst):
        return ("formation.nominal_from_plant" if inst.key == "formation"
                else f"{inst.key}.nominal_from_plant")

    def who(insts):
        s = ", ".join(f"'{i.name}'" for i in insts[:4])
        return s + (f" (and {len(insts) - 4} more)" if len(insts) > 4 else "")

    for model, insts in unlike.items():
        system.warn(f"{system.file}: {fix_key(insts[0])}.inverse_model: controller {who(insts)} "
                    f"drives a {model} plant, not AuvPlant/NativeAuvPlant, with inverse_model = "
                    "\"full\" (the exact inverse of its nom_* REMUS 100 model; a nominal term the "
                    "plant lacks, e.g. Y_v|v| = -1310 kg/m, acts as negative damping, SPEC §12.2): "
                    f"set {fix_key(insts[0])}.inverse_model = \"inertia\", or the nom_* to the "
                    "plant's coefficients")
    for diff, insts in differ.items():
        n_diff, shown = diff[-1], "; ".join(diff[:-1])
        more = f" and {n_diff - len(diff[:-1])} more" if n_diff > len(diff[:-1]) else ""
        system.warn(f"{system.file}: {fix_key(insts[0])}: the nom_* of controller {who(insts)} "
                    f"differ from the plant's own coefficients (nominal vs plant: {shown}{more}) "
                    f"with inverse_model = \"full\" (SPEC §12.2): set {opt_key(insts[0])} = true "
                    "to copy them, or inverse_model = \"inertia\"")
