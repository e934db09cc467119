"""Reference harnesses of SPEC §11 (double-integrator closed loop and observer test).

Not a hot path of any FMU; uses numpy for recording and for the vectorised closed-form disturbance
integrals.  Plant (SPEC §11): ż1 = z2, ż2 = U + Ud(t) on 5 channels, U held over [t_k, t_k+1),
stepped exactly::

    z2 += U h + ∫_t^{t+h} Ud,    z1 += z2 h + U h²/2 + ∫_0^h (h−τ) Ud(t+τ) dτ

Order per step (SPEC §11): e, ė from the true state; Ûd_k = estimate(z2_k); U_k; advance(U_k).
"""

from __future__ import annotations

import math

import numpy as np

from .channel_core import ControllerConfig, ControllerCore, tracking_errors
from .disturbance import Disturbance
from .observers import make_observer
from .reference import HelixPath, formation_reference, slot_offset
from .vehicle import Vehicle, VehicleParams, j_apply

__all__ = ["run_double_integrator", "run_observer_test", "settling_time", "Z1_0_PAPER62",
           "run_auv_loop"]

#: Initial state of SPEC §11 / §8 (sec 6.2): x = 52, y = 10, z = 3 m, θ = 0, ψ = 0.5 rad.
Z1_0_PAPER62 = (52.0, 10.0, 3.0, 0.0, 0.5)


def settling_time(t, e, tol: float = 0.01) -> np.ndarray:
    """Per channel: the first t after which |e| < tol for all remaining samples (SPEC §11).

    ``t`` shape (N,), ``e`` shape (N, 5).  Returns t[0] if always inside, inf if the last sample
    is outside.
    """
    t = np.asarray(t)
    e = np.abs(np.asarray(e))
    out = np.empty(e.shape[1])
    for i in range(e.shape[1]):
        bad = np.nonzero(e[:, i] >= tol)[0]
        if bad.size == 0:
            out[i] = t[0]
        elif bad[-1] == t.size - 1:
            out[i] = math.inf
        else:
            out[i] = t[bad[-1] + 1]
    return out


def run_double_integrator(cfg: ControllerConfig | None = None, h: float = 0.01, T: float = 300.0,
                          z1_0=Z1_0_PAPER62, z2_0=None, disturbance: Disturbance | None = None,
                          path: HelixPath | None = None, a: float = 0.0, b: float = 0.0,
                          core: ControllerCore | None = None) -> dict:
    """Closed-loop reference harness of SPEC §11 (double integrator, exact ZOH plant step).

    ``cfg``: controller configuration (default [D]); ``h`` [s]; ``T`` [s]; ``z1_0``, ``z2_0``:
    initial state (default SPEC §11: [52, 10, 3, 0, 0.5], 0); ``disturbance``: default 'paper63';
    ``path``/(``a``, ``b``): reference (default the leader helix, offset 0); ``core``: use this
    ControllerCore instead of building one from cfg.

    Returns a dict of numpy arrays sampled at t_k = k h, k = 0..N (N = round(T/h)):
    t (N+1,), z1, z2, e, e_dot, U, Ud, Ud_hat, rho, eps, s (N+1, 5); and scalars/lists
    violations (strict), margin_exits, rearms, viol_per_channel, margin_exits_per_channel,
    rearms_per_channel (SPEC §12.3), events, core, and nonfinite_at (the
    first t at which the plant state is not finite, else None; later samples are NaN).  U at the
    last sample is computed but not applied.
    """
    cfg = ControllerConfig() if cfg is None else cfg
    core = ControllerCore(cfg) if core is None else core
    dist = Disturbance("paper63") if disturbance is None else disturbance
    path = HelixPath() if path is None else path
    N = int(round(T / h))
    tk = np.arange(N + 1) * h
    UdA = dist.value_array(tk)
    I1A, I2A = dist.increment_array(tk, h)
    I1L = I1A.tolist()
    I2L = I2A.tolist()
    z1 = [float(x) for x in z1_0]
    z2 = [0.0] * 5 if z2_0 is None else [float(x) for x in z2_0]
    rec = {k: np.empty((N + 1, 5)) for k in ("z1", "z2", "e", "e_dot", "U", "Ud_hat", "rho", "eps", "s")}
    R_z1, R_z2, R_e, R_ed = rec["z1"], rec["z2"], rec["e"], rec["e_dot"]
    R_U, R_Ud, R_rho, R_eps, R_s = rec["U"], rec["Ud_hat"], rec["rho"], rec["eps"], rec["s"]
    hh = 0.5 * h * h
    nonfinite_at = None
    isfinite = math.isfinite
    for k in range(N + 1):
        t = k * h
        if not all(isfinite(x) for x in z1) or not all(isfinite(x) for x in z2):
            nonfinite_at = t
            for arr in rec.values():
                arr[k:] = np.nan
            break
        z1d, z2d, z1dd = formation_reference(t, path, a, b)
        e, ed = tracking_errors(z1, z2, z1d, z2d)
        res = core.step(t, e, ed, z1dd, z2)
        U = res.U
        R_z1[k] = z1
        R_z2[k] = z2
        R_e[k] = e
        R_ed[k] = ed
        R_U[k] = U
        R_Ud[k] = res.Ud_hat
        R_rho[k] = res.rho
        R_eps[k] = res.eps
        R_s[k] = res.s
        if k == N:
            break
        core.advance(U, h)
        i1 = I1L[k]
        i2 = I2L[k]
        for i in range(5):
            u = U[i]
            z1[i] = z1[i] + z2[i] * h + u * hh + i2[i]
            z2[i] = z2[i] + u * h + i1[i]
    out = dict(rec)
    vpc, mpc, rpc = core.counts_per_channel()
    out.update(t=tk, Ud=UdA, violations=core.violations, margin_exits=core.margin_exits,
               rearms=core.rearms, nonfinite_at=nonfinite_at, events=list(core.events), core=core,
               viol_per_channel=vpc, margin_exits_per_channel=mpc, rearms_per_channel=rpc)
    return out


def run_observer_test(observer: str = "ftsmdo_implicit", h: float = 0.01, T: float = 1000.0,
                      disturbance: Disturbance | None = None, t_band: float = 20.0,
                      **gains) -> dict:
    """Observer test harness of SPEC §11: plant input U = −0.25 z1 − z2 (no compensation),
    z(0) = 0, exact ZOH plant step, residual Ud − Ûd.

    ``observer`` and ``gains`` as for :func:`observers.make_observer`; ``disturbance`` default
    'paper61' with u_i = 1.  Returns dict: t, residual (N+1, 5), innovation s = z2 − ẑ2 (N+1, 5;
    NaN for observers without one), band_lo, band_hi, rms (5 each, over t ≥ t_band), finite (bool).
    """
    dist = Disturbance("paper61") if disturbance is None else disturbance
    obs = [make_observer(observer, **gains) for _ in range(5)]
    N = int(round(T / h))
    tk = np.arange(N + 1) * h
    UdA = dist.value_array(tk)
    I1A, I2A = dist.increment_array(tk, h)
    I1L = I1A.tolist()
    I2L = I2A.tolist()
    z1 = [0.0] * 5
    z2 = [0.0] * 5
    est = np.empty((N + 1, 5))
    innov = np.empty((N + 1, 5))
    hh = 0.5 * h * h
    row = [0.0] * 5
    srow = [0.0] * 5
    for k in range(N + 1):
        for i in range(5):
            row[i] = obs[i].estimate(z2[i])
            srow[i] = getattr(obs[i], "s", math.nan)
        est[k] = row
        innov[k] = srow
        if k == N:
            break
        i1 = I1L[k]
        i2 = I2L[k]
        for i in range(5):
            u = -0.25 * z1[i] - z2[i]
            obs[i].advance(u, h)
            z1[i] = z1[i] + z2[i] * h + u * hh + i2[i]
            z2[i] = z2[i] + u * h + i1[i]
    resid = UdA - est
    m = tk >= t_band - 1e-9
    rb = resid[m]
    finite = bool(np.all(np.isfinite(resid)))
    return dict(t=tk, residual=resid, innovation=innov, band_lo=rb.min(axis=0), band_hi=rb.max(axis=0),
                rms=np.sqrt(np.mean(rb ** 2, axis=0)), finite=finite)


def run_auv_loop(h: float = 0.01, T: float = 20.0, eta0=(60.0, 0.0, 0.0, 0.0, math.pi / 2),
                 nu0=(0.0, 0.0, 0.0, 0.0, 0.0), cfg: ControllerConfig | None = None,
                 side: int = 0, R_f: float = 5.0, beta_f: float = math.pi / 4,
                 path: HelixPath | None = None, disturbance: Disturbance | None = None,
                 current=(0.0, 0.0), current_known: bool = False, max_internal_step: float = 0.01,
                 params: VehicleParams | None = None, delay: int = 0) -> dict:
    """One AUV closed loop as direct calls of the fmu_src math, without FMI (issue 3, 5).

    The same operations, in the same order, as the four FMUs under the orchestrator's master
    (docs/ARCHITECTURE.md): at t_k the controller samples the plant state, the reference and
    computes τ_k (SPEC §7 with the exact inverse and the observer fed U_applied); the plant then
    integrates [t_k, t_k+1) with RK4 sub-steps ≤ ``max_internal_step`` and the disturbance held at
    U_d(t_k). ``delay=0`` is Gauss–Seidel; ``delay=1`` applies τ_{k−1} (τ_{−1} = 0, the controller
    FMU's initial output), which is what a Jacobi master does. ``cfg.inverse_model`` selects the
    controller's inverse (SPEC §12.2; the nominal model is the plant's, ``params``). Returns arrays t (N,), eta, nu, e, U, tau (N, 5) sampled at t_k
    (e, U, τ computed at t_k; eta, nu the state at t_k).
    """
    cfg = ControllerConfig() if cfg is None else cfg
    core = ControllerCore(cfg)
    veh = Vehicle(params)
    inertia = cfg.inverse_model == "inertia"
    path = HelixPath() if path is None else path
    ab = slot_offset(R_f, beta_f, side) if side else (0.0, 0.0)
    dist = Disturbance("paper63") if disturbance is None else disturbance
    cs, cd = current
    ics, icd = (cs, cd) if current_known else (0.0, 0.0)
    nsub = max(1, math.ceil(h / max_internal_step - 1e-9))
    hs = h / nsub
    eta, nu = [float(x) for x in eta0], [float(x) for x in nu0]
    N = int(round(T / h))
    out = {k: np.empty((N, 5)) for k in ("eta", "nu", "e", "U", "tau")}
    pending = [[0.0] * 5 for _ in range(delay)]
    for k in range(N):
        t = k * h
        z2 = j_apply(eta, nu)
        z1d, z2d, zdd = formation_reference(t, path, *ab)
        e, e_dot = tracking_errors(eta, z2, z1d, z2d)
        res = core.step(t, e, e_dot, zdd, z2)
        tau = (veh.inverse_inertia(eta, nu, res.U) if inertia
               else veh.inverse(eta, nu, res.U, ics, icd))
        core.advance(res.U, h)
        out["eta"][k], out["nu"][k], out["e"][k], out["U"][k], out["tau"][k] = eta, nu, res.e, res.U, tau
        if delay:
            pending.append(tau)
            tau = pending.pop(0)
        d = dist.value(t)
        for _ in range(nsub):
            eta, nu = veh.rk4_step(eta, nu, tau, d, cs, cd, hs)
    out["t"] = np.arange(N) * h
    return out
