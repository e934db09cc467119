"""Formation slots for N followers (SPEC §2): the default slot pattern and the separation check.

**Slot geometry (SPEC §2).** A follower's slot is the offset d = (a, b) [m] in the leader's
horizontal path frame (a along-track, b starboard) of its FormationReference:
``(a, b) = R_f (−cos β_f, side·sin β_f)`` (:func:`pppmath.reference.slot_offset`).

**Default pattern ("wedge").** With one ``R_f`` and one ``beta_f`` for the whole formation, the
followers fill rows behind the leader. Row r (r = 1, 2, ...) lies r·R_f·cos β_f behind the leader
and holds 2r slots at the lateral offsets ±j·R_f·sin β_f, j = r, r−1, ..., 1. Each side (the
``sides`` list, default +1, −1, +1, ... = starboard, port, ...) takes its slots in the order
row 1 j=1; row 2 j=2, j=1; row 3 j=3, j=2, j=1; ...: the arm of the V first (j = r: the slot
r·R_f from the leader on bearing β_f), then the row's inner slots. So followers 1 and 2 have the
paper's two slots (SPEC §2), 3 and 4 extend the V, 5 and 6 fill row 2, and so on; neighbours
are R_f·cos β_f apart along-track and R_f·sin β_f (inner) or 2·R_f·sin β_f (across) laterally.
``pattern = "v"`` keeps only the arms (the m-th follower of a side sits m·R_f from the leader).
Per-follower lists ``R_f = [...]`` or ``beta_f = [...]`` give each slot explicitly (no pattern).

An arm slot is given to the reference as (r·R_f, β_f, side), exactly; an inner slot as
(√(a² + b²), atan2(|b|, −a), side).

**Separation check.** At setup, in a scenario with a ``[formation]``, every pair of its vehicles'
slots on the same leader path (the leader's own slot (0, 0) included) must be at least
``formation.min_separation`` apart (default 2 m, a REMUS 100 is 1.6 m long); independent vehicles
of other scenarios (the comparison studies) may share a path. In every scenario a slot must be
closer to the leader than the helix radius R0 (the FormationReference requires R_f < R0).
"""
from __future__ import annotations

import math

__all__ = ["PATTERNS", "MIN_SEPARATION_DEFAULT", "pattern_slots", "check_slot_separation"]

PATTERNS = ("wedge", "v")
MIN_SEPARATION_DEFAULT = 2.0   # m; a REMUS 100 is 1.6 m long (Prestero 2001)


def _side_sequence(pattern: str):
    """(row, j) of the m-th slot of one side, m = 0, 1, ... (see the module doc)."""
    r = 1
    while True:
        if pattern == "v":
            yield r, r
        else:
            for j in range(r, 0, -1):
                yield r, j
        r += 1


def pattern_slots(R_f: float, beta_f: float, sides: list, pattern: str = "wedge") -> list:
    """Reference parameters (R_f_k [m], beta_f_k [rad], side_k) of each follower for one R_f, beta_f.

    Followers 1 and 2 with the default sides get (R_f, beta_f, ±1) unchanged (the paper's slots).
    """
    seqs = {1: _side_sequence(pattern), -1: _side_sequence(pattern)}
    out = []
    for s in sides:
        r, j = next(seqs[s])
        if j == r:                       # on the arm of the V: exact multiple of R_f
            out.append((R_f * r if r > 1 else R_f, beta_f, s))
        else:
            a = -r * R_f * math.cos(beta_f)
            b = j * R_f * math.sin(beta_f)
            out.append((math.hypot(a, b), math.atan2(b, -a), s))
    return out


def _path_key(inst):
    return tuple(inst.value(n) for n in ("R0", "period", "climb", "x_c", "y_c", "z_0"))


def check_slot_separation(system) -> None:
    """Setup error when two slots on one leader path coincide or are closer than the minimum,
    or a slot is not inside the helix radius (module doc). Raises ScenarioError (one line)."""
    import numpy as np

    from pppauv_cosim.fmu_src.pppmath.reference import slot_offset

    form = system.scenario.formation
    dmin = float((form or {}).get("min_separation", MIN_SEPARATION_DEFAULT) or 0.0)
    # separation: among the vehicles of a [formation] only (independent vehicles of a comparison
    # scenario may share one path on purpose: they do not interact)
    in_formation = {v.reference for v in system.vehicles} if form is not None else set()
    groups: dict = {}
    for inst in system.instances.values():
        vs = inst.fmu.variables
        if not all(n in vs for n in ("R_f", "beta_f", "side", "R0")):
            continue
        side = inst.value("side")
        R_f, beta = float(inst.value("R_f")), float(inst.value("beta_f"))
        a, b = slot_offset(R_f, beta, side) if side else (0.0, 0.0)
        R0 = float(inst.value("R0"))
        if side and R_f >= R0:
            key = inst.setting_key("R_f") or f"{inst.key}.parameters.R_f"
            raise system.error(key, f"the slot of '{inst.name}' is R_f = {R_f:g} m from the leader, "
                               f"not inside the helix radius R0 = {R0:g} m",
                               "give a smaller formation.R_f (the default pattern puts row r at "
                               "r*R_f) or per-follower R_f/beta_f lists")
        if inst.name in in_formation:
            groups.setdefault(_path_key(inst), []).append((inst, a, b))
    for members in groups.values():
        if len(members) < 2:
            continue
        P = np.array([[a, b] for _, a, b in members])
        D = np.hypot(P[:, None, 0] - P[None, :, 0], P[:, None, 1] - P[None, :, 1])
        np.fill_diagonal(D, np.inf)
        i, j = np.unravel_index(int(np.argmin(D)), D.shape)
        if D[i, j] < dmin or D[i, j] == 0.0:
            i, j = sorted((int(i), int(j)))
            (ia, aa, ba), (ib, ab_, bb) = members[i], members[j]
            key = next((k for k in (ib.setting_key("R_f"), ib.setting_key("side"))
                        if k), f"{ib.key}.parameters.R_f")
            what = "coincide" if D[i, j] == 0.0 else f"are {D[i, j]:.3g} m apart"
            raise system.error(
                key, f"the slots of '{ia.name}' ({aa:.3g}, {ba:.3g}) m and '{ib.name}' "
                f"({ab_:.3g}, {bb:.3g}) m {what}, closer than formation.min_separation = {dmin:g} m "
                "(SPEC §2: (a, b) = R_f(-cos beta_f, side sin beta_f))",
                "give distinct slots: per-follower R_f/beta_f/sides lists, a larger R_f, or "
                "leave them to the default pattern; or lower formation.min_separation")
