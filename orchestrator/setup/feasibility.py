"""Setup-phase domain checks of the PPController (SPEC §9 P1-P8), registered with the system.

Every PPController instance of a scenario is checked before any step, so an infeasible
configuration stops at setup with one line naming the file, the key and the fix (exit 2):

* P8 parameter rules (odd powers, κ3 > ½, 0 ≤ δ ≤ 1, ρ0 > ρ∞ > 0, σ, t_f > 0, ...);
* the ρ∞ floor of P2 for the instance's actual step h (the floor grows with h);
* the explicit FT-SMDO stability bound a1·h < 2 (SPEC §5.2a);
* SPEC §9 finding 1: with ``auto_rho0 = false`` the initial error must lie inside the envelope,
  |e_i(t0)| < ρ0 (computed from the connected AuvPlant's initial state and FormationReference);
* |θ0| and |θ_d| below θ_max (SPEC §1).

Third-party blocks (not our built-in models) are skipped where a check needs their internals.
"""
from __future__ import annotations

import math

from pppauv_cosim.fmu_src.pppmath.channel_core import (CHANNELS, FMU_PARAMETER_NAMES, ControllerCore,
                                          config_from_fmu, tracking_errors)
from pppauv_cosim.fmu_src.pppmath.envelope import validate_parameters
from pppauv_cosim.fmu_src.pppmath.reference import HelixPath, formation_reference, slot_offset

from ..fmus.sources import model_family
from .system import add_feasibility_check

_SPEC_FIX = "see SPEC §9 (robust-product requirements) and README 'Deviations from the paper'"
#: initial position errors above this [m] get a setup warning (measured with the defaults: a
#: follower 104 m off its slot converges, 204 m off the plant's pitch diverges within 1.3 s)
LARGE_INITIAL_ERROR = 100.0


#: where a [formation] scenario sets the parameters of each expanded block
_FORMATION_TABLE = {"PPController": "formation.controller", "AuvPlant": "formation.plant",
                    "FormationReference": "formation.reference",
                    "OceanDisturbance": "formation.disturbance_params"}


def _key(inst, name):
    """The scenario key that sets (or would set) parameter ``name`` of ``inst``."""
    k = inst.setting_key(name)
    if k:
        return k
    if inst.key == "formation":      # an expanded block: its parameter table in [formation]
        return f"{_FORMATION_TABLE.get(inst.model_name, 'formation.' + inst.name)}.{name}"
    return f"{inst.key}.parameters.{name}"


def _fmu_name_of(problem: str) -> str | None:
    """The FMU parameter a validate_parameters()/validate() message is about."""
    head = problem.split(" ", 1)[0]
    if head == "a1*h":                     # explicit FT-SMDO stability a1*h < 2
        return "a1"
    field = head.split("[", 1)[0]
    if "[" in head and field in ("rho_inf", "Ud_dot_max"):       # rho_inf[0] (x) -> rho_inf_x
        try:
            idx = int(head.split("[", 1)[1].split("]", 1)[0])
            return f"{field}_{CHANNELS[idx]}"
        except (ValueError, IndexError):
            return field
    return FMU_PARAMETER_NAMES.get(field, field)


def _connected(system, inst, var, model):
    c = system.source_of(inst.name, var)
    if c is None:
        return None
    src = system.instances.get(c.src)
    if src is None or model_family(src.model_name) != model:     # AuvPlant or NativeAuvPlant
        return None
    return src


def check_pp_controller(system, inst):
    """SPEC §9 checks of one PPController instance (see module docstring). The math layer also
    reports its findings with warnings.warn: they are collected as setup warnings (one line
    each), never printed as Python warnings."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _check_pp_controller(system, inst)


def _check_pp_controller(system, inst):
    get = inst.value
    try:
        cfg = config_from_fmu(get)
    except (TypeError, ValueError) as exc:
        raise system.error(inst.key, f"invalid PPController parameters: {exc}", _SPEC_FIX)
    for problem in validate_parameters(cfg):
        name = _fmu_name_of(problem)
        raise system.error(_key(inst, name), problem,
                           "fix the value (SPEC §9 P8 lists the rules)")
    try:
        core = ControllerCore(cfg)
    except ValueError as exc:
        raise system.error(inst.key, str(exc), _SPEC_FIX)
    theta_max = get("theta_max") or 1.2
    plant = _connected(system, inst, "x", "AuvPlant")
    ref = _connected(system, inst, "x_d", "FormationReference")
    if plant is not None and ref is not None:
        _check_initial_state(system, inst, cfg, plant, ref, theta_max)
    _check_floor(system, inst, core)


def _check_floor(system, inst, core):
    """The P2 floor for the instance's step. floor_policy 'raise' is the FMU's default (it raises
    rho_inf to the floor itself when a host chooses a larger step, SPEC §13.2): left at that
    default it is checked as 'error', a scenario states its step, so a shortfall is reported
    before the run; set in the scenario, the raise is reported as a warning naming the new
    values and the run goes on with them."""
    import dataclasses

    h = system.simulation.step * inst.rate
    if core.cfg.floor_policy == "raise" and inst.setting_key("floor_policy") is None:
        core = ControllerCore(dataclasses.replace(core.cfg, floor_policy="error"))
    for problem in core.validate(h):
        name = _fmu_name_of(problem)
        if name and name.startswith("rho_inf"):
            raise system.error(
                _key(inst, name), f"infeasible: {problem}",
                f"raise it to the floor (auto floor for this step: "
                f"{', '.join(f'{v:.4g}' for v in core.floor(h))}), use a smaller step, or set "
                "floor_policy = 'warn' to run anyway (SPEC §9 finding 3: the run then leaves "
                "the envelope and becomes non-finite)")
        raise system.error(_key(inst, name), f"infeasible: {problem}", _SPEC_FIX)
    for w in core.validation_warnings:
        system.warn(f"{system.file}: {inst.key}: {w}")
    cfg = core.cfg
    if cfg.floor_policy == "raise":      # the run uses the raised values; the rest is reported
        cfg = dataclasses.replace(cfg, rho_inf=core.rho_inf, floor_policy="warn")
    _check_real_floor(system, inst, cfg, h)


def _check_real_floor(system, inst, cfg, h):
    """SPEC §12.1: the P2 floor for the residual the co-simulation really produces (U_d held
    over the step unless the master passes input derivatives; the explicit FT-SMDO's chattering
    band). Below k_s·|Ũd|/Φ* but at or above |Ũd|/Φ* the equilibrium exists without the safety
    factor: a warning. Below |Ũd|/Φ* (no equilibrium against that residual): an error with
    floor_policy 'error', a warning with 'warn'."""
    from .. import floor_model

    if cfg.law != "pp_iftsmc" or cfg.floor_policy == "off":
        return
    plant = _connected(system, inst, "x", "AuvPlant")
    pname = plant.name if plant is not None else None
    fl, res, texts, ps = floor_model.floor(
        cfg, h, lambda c: floor_model.input_treatment(system, pname, c))
    rho = list(cfg.rho_inf)
    short, low = [], []
    for i, c in enumerate(CHANNELS):
        if rho[i] >= fl[i] * (1.0 - 0.02):
            continue
        margin = rho[i] * ps / res[i] if res[i] > 0 else math.inf
        (low if margin < 1.0 - 0.02 else short).append((i, c, margin))   # 2 %: rounded defaults
    treat = floor_model.input_treatment(system, pname, "x")
    brief = (f"U_d {treat} over h = {h:g} s" if cfg.observer != "ftsmdo_explicit" else
             "the explicit FT-SMDO's chattering band")
    what = (f"observer {cfg.observer!r}, U_d {treat} over the step h = {h:g} s"
            if cfg.observer != "ftsmdo_explicit" else
            f"observer 'ftsmdo_explicit' (chattering band 2*gamma_o = {2 * cfg.gamma_o:g})")

    def lst(items):
        i, c, m = items[0]
        first = (f"rho_inf_{c} = {rho[i]:.4g} < floor {fl[i]:.4g} (predicted band +-{res[i]:.3g} "
                 f"= {texts[i]}; rho_inf*Phi*/band = {m:.2f})")
        rest = ", ".join(f"{c2} {rho[i2]:.4g} < {fl[i2]:.4g}" for i2, c2, _ in items[1:])
        return first + (f"; also {rest}" if rest else "")

    if low:
        i0, c0, _ = low[0]
        msg = (f"infeasible: {lst(low)} for the residual of {what}: below |Ud_tilde|/Phi* no "
               f"equilibrium holds the error inside the envelope (SPEC §9 P2, §12.1)")
        fix = (f"raise rho_inf_{c0} to >= {fl[i0]:.4g} (k_s = {cfg.floor_ks:g})"
               + (", use observer = 'ftsmdo_implicit'" if cfg.observer == "ftsmdo_explicit" else
                  ", use a smaller step")
               + " or set floor_policy = 'warn' to run anyway (re-arms expected)")
        if cfg.floor_policy in ("error", "raise"):
            raise system.error(_key(inst, f"rho_inf_{c0}"), msg, fix)
        system.warn(f"{system.file}: {_key(inst, f'rho_inf_{c0}')}: infeasible for {brief}: "
                    f"rho_inf of {_names(low)} below the floor (floor_policy 'warn': "
                    f"re-arms expected; {_DETAILS})",
                    details=f"{msg}; fix: {fix}")
    if short:
        system.warn(f"{system.file}: {inst.key}: the safety factor k_s = {cfg.floor_ks:g} of the "
                    f"rho_inf floor is used up for {brief} ({_names(short)}); expect |e| near "
                    f"rho_inf at the band's peaks ({_DETAILS})",
                    details=f"the safety factor k_s = {cfg.floor_ks:g} of the rho_inf floor is "
                    f"used up for the residual of {what}: {lst(short)}; expect |e| near rho_inf "
                    "at the band's peaks; fix: raise rho_inf to the floor, or use FMUs with input "
                    "derivatives (the native FMUs)")


_DETAILS = "details in the run folder's metadata.json"


def _names(items) -> str:
    return ", ".join(c for _, c, _ in items)


def _check_initial_state(system, inst, cfg, plant, ref, theta_max):
    t0 = system.simulation.start
    z1 = [float(plant.value(f"{c}0") or 0.0) for c in CHANNELS]
    if not abs(z1[3]) < theta_max:
        raise system.error(_key(plant, "theta0"),
                           f"|theta0| = {abs(z1[3]):.4g} rad is not below theta_max = {theta_max} "
                           "(J(eta) is singular at pi/2, SPEC §1 and §10 erratum 30)",
                           "draw or set theta0 inside (-theta_max, theta_max)")
    side = int(ref.value("side") or 0)
    path = HelixPath(R0=float(ref.value("R0")), period=float(ref.value("period")),
                     climb=float(ref.value("climb")), x_c=float(ref.value("x_c")),
                     y_c=float(ref.value("y_c")), z_0=float(ref.value("z_0")))
    ab = slot_offset(float(ref.value("R_f")), float(ref.value("beta_f")), side) if side else (0.0, 0.0)
    z1d, _, _ = formation_reference(t0, path, *ab)
    if not abs(z1d[3]) < theta_max:
        raise system.error(ref.key, f"the reference pitch |theta_d| = {abs(z1d[3]):.4g} rad is not "
                           f"below theta_max = {theta_max} (SPEC §1)", "reduce the climb rate")
    e, _ = tracking_errors(z1, [0.0] * 5, z1d, [0.0] * 5)
    far = [(c, ei) for c, ei in zip(CHANNELS[:3], e[:3]) if abs(ei) > LARGE_INITIAL_ERROR]
    if far and cfg.auto_rho0:
        lst = ", ".join(f"|e_{c}(t0)| = {abs(ei):.4g} m" for c, ei in far)
        system.warn(
            f"{system.file}: {plant.key}: large initial tracking error of '{inst.name}' ({lst}): "
            f"the envelope starts at rho0 = |e|/w0 = {max(abs(ei) for _, ei in far) / cfg.w0:.4g} "
            "m and the control effort grows with it; beyond about 100 m the plant may leave its "
            "valid range (|theta| >= theta_max) -- start nearer to the reference or limit "
            "tau_*_max")
    if not cfg.auto_rho0:
        rho0 = cfg.rho0
        bad = [(c, ei) for c, ei in zip(CHANNELS, e) if not abs(ei) < rho0]
        if bad:
            lst = ", ".join(f"{c}: |e(t0)| = {abs(ei):.4g}" for c, ei in bad)
            raise system.error(
                _key(inst, "auto_rho0"),
                f"infeasible: the initial tracking error lies outside the envelope rho0 = {rho0} "
                f"({lst}); the error conversion is undefined at t0 (SPEC §9 finding 1, §10 "
                "erratum 28)", "set auto_rho0 = true (SPEC §9 P1) or raise rho0 above |e(t0)|")
        if cfg.delta == 0.0:
            zero = [c for c, ei in zip(CHANNELS, e) if ei == 0.0]
            if zero:
                system.warn(f"{system.file}: {inst.key}: delta = 0 with e(t0) = 0 on "
                            f"{', '.join(zero)}: that channel falls back to delta = 1 (SPEC §9 P3)")


add_feasibility_check(check_pp_controller, model="PPController", name="SPEC §9 PPController")
