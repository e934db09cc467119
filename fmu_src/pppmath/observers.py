"""Disturbance observers, discrete-time execution forms for a fixed step h (SPEC §5.2).

Every observer is SCALAR per channel and estimates the lumped disturbance ``Ud`` of
``ż2 = U + Ud`` (P26).  Units: z2 in m/s or rad/s, U and Ûd in m/s² or rad/s², h in s.

Common protocol (SPEC §7 steps 3 and 7)::

    Ud_hat = obs.estimate(z2_k)      # step 3; the first call ever initialises ẑ2 = z2_0, Ûd_0 = 0
    obs.advance(U_applied_k, h)      # step 7; the input actually applied over [t_k, t_k + h)

``estimate`` does not change the state that the next ``estimate`` depends on, so calling it twice
at the same step with the same z2 gives the same result.  ``get_state()`` returns a flat list of
floats and ``set_state()`` restores it exactly; ``reset()`` returns to the freshly constructed state.

Sign convention (SPEC §5, REQUIRED): ``s = z2 − ẑ2`` (measured minus estimate), all gains > 0.
"""

from __future__ import annotations

import math

from .sigfun import sgn, sig

__all__ = [
    "ImplicitFTSMDO", "ExplicitFTSMDO", "SMDO", "ESO", "NoObserver",
    "make_observer", "OBSERVER_NAMES", "eso_matrices",
]

OBSERVER_NAMES = ("ftsmdo_implicit", "ftsmdo_explicit", "smdo", "eso", "none")


def _check_pos(name: str, value: float) -> float:
    value = float(value)
    if not (value > 0.0) or math.isinf(value):
        raise ValueError(f"observer: {name} = {value!r} must be a positive finite number (SPEC §5)")
    return value


def _check_mn(m, n) -> float:
    if int(m) != m or int(n) != n or m <= 0 or n <= 0 or m % 2 == 0 or n % 2 == 0 or not m < n:
        raise ValueError(f"observer: m = {m!r}, n = {n!r} must be odd positive integers with m < n "
                         "(SPEC §5.1, P54, §9 P8)")
    return float(m) / float(n)


def _set_ftsmdo_gains(obs, a1, a2, m, n, gamma_o) -> None:
    """Checked FT-SMDO gains a1, a2 > 0, m < n odd, γ_o > 0 (SPEC §5.1, P54) on ``obs``."""
    obs.a1 = _check_pos("a1", a1)
    obs.a2 = _check_pos("a2", a2)
    obs.expo = _check_mn(m, n)
    obs.m, obs.n = int(m), int(n)
    obs.gamma_o = _check_pos("gamma_o", gamma_o)


class _Base:
    """Shared get_state/set_state machinery; subclasses list their state attributes in _STATE."""

    _STATE: tuple[str, ...] = ()

    def get_state(self) -> list[float]:
        """Flat list of floats that restores the observer exactly via set_state."""
        return [float(getattr(self, k)) for k in self._STATE]

    def set_state(self, state) -> None:
        """Restore a state produced by get_state (exact, bit for bit)."""
        if len(state) != len(self._STATE):
            raise ValueError(f"{type(self).__name__}.set_state: expected {len(self._STATE)} values, "
                             f"got {len(state)}")
        for k, v in zip(self._STATE, state):
            setattr(self, k, float(v))

    @property
    def state_size(self) -> int:
        """Number of floats in get_state()."""
        return len(self._STATE)


class ImplicitFTSMDO(_Base):
    """Implicit-Euler finite-time sliding-mode disturbance observer (SPEC §5.2b, RECOMMENDED; P54).

    ::

        s̃ = z2_k − ẑ2_{k−1} − h U_{k−1}                                (predicted innovation)
        s + h(a1 s + a2 sig^{m/n}(s)) + hγ_o Sgn(s) ∋ s̃                (unique solution s_k)
        ẑ2_k = z2_k − s_k,   Ûd_k = (s̃ − s_k)/h,   init ẑ2_0 = z2_0, Ûd_0 = 0

    Gains: a1 [1/s], a2 [(unit/s)^(1−m/n)/s], m < n odd, γ_o [unit/s²] (choose γ_o ≥ sup|Ud|).
    Residual ≈ ½h·|U̇d| (SPEC §5.2b); chatter-free.
    """

    _STATE = ("initialized", "zhat", "zpred", "h", "ud_hat", "s")

    def __init__(self, a1: float = 15.0, a2: float = 0.1, m: int = 3, n: int = 5,
                 gamma_o: float = 3.2):
        _set_ftsmdo_gains(self, a1, a2, m, n, gamma_o)
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next estimate() re-initialises ẑ2 = z2."""
        self.initialized = 0.0
        self.zhat = 0.0    # ẑ2_k (after the last estimate)
        self.zpred = 0.0   # ẑ2_{k-1} + h U_{k-1} (prediction used by the next estimate)
        self.h = 0.0       # step of the last advance
        self.ud_hat = 0.0
        self.s = 0.0

    def _solve(self, s_tilde: float, h: float) -> float:
        """Solve s + h(a1 s + a2 sig^{m/n}(s)) + hγ_o Sgn(s) ∋ s̃ (SPEC §5.2b)."""
        hg = h * self.gamma_o
        mag = abs(s_tilde)
        if mag <= hg:
            return 0.0
        R = mag - hg
        c1 = 1.0 + h * self.a1
        c2 = h * self.a2
        e = self.expo
        # f(x) = c1 x + c2 x^e − R, increasing and concave on x > 0; root in (0, R/c1].
        hi = R / c1
        lo = 0.0
        x = hi
        for _ in range(60):
            xe = x ** e
            f = c1 * x + c2 * xe - R
            if f > 0.0:
                hi = x
            elif f < 0.0:
                lo = x
            else:
                break
            fp = c1 + c2 * e * xe / x
            xn = x - f / fp
            if not (lo < xn < hi):
                xn = 0.5 * (lo + hi)
            if abs(xn - x) <= 1e-16 * x or xn == x:
                x = xn
                break
            x = xn
        return x if s_tilde > 0.0 else -x

    def estimate(self, z2: float) -> float:
        """Return Ûd_k for the measured z2_k [unit/s] (SPEC §5.2b); first call: ẑ2 = z2, Ûd = 0."""
        z2 = float(z2)
        if not self.initialized:
            self.initialized = 1.0
            self.zhat = z2
            self.zpred = z2
            self.s = 0.0
            self.ud_hat = 0.0
            return 0.0
        h = self.h
        s_tilde = z2 - self.zpred
        if h <= 0.0:        # estimate() again before any advance(): nothing to learn from
            self.s = s_tilde
            self.zhat = self.zpred
            self.ud_hat = 0.0
            return 0.0
        s = self._solve(s_tilde, h)
        self.s = s
        self.zhat = z2 - s
        self.ud_hat = (s_tilde - s) / h
        return self.ud_hat

    def advance(self, U_applied: float, h: float) -> None:
        """Tell the observer the input U_k [unit/s²] applied over the step h [s] (SPEC §7 step 7)."""
        if not self.initialized:
            return
        self.h = float(h)
        self.zpred = self.zhat + self.h * float(U_applied)


class ExplicitFTSMDO(_Base):
    """Explicit-Euler FT-SMDO (SPEC §5.2a, PAPER-faithful; P54).

    ::

        s_k = z2_k − ẑ2_k,   Ûd_k = a1 s_k + a2 sig^{m/n}(s_k) + γ_o sgn(s_k)
        ẑ2_{k+1} = ẑ2_k + h(U_k + Ûd_k),   init ẑ2_0 = z2_0

    Stable for a1 h < 2.  Ûd chatters with amplitude ≈ 2γ_o (SPEC §5.2a, §9 P7).
    """

    _STATE = ("initialized", "zhat", "ud_hat", "s")

    def __init__(self, a1: float = 15.0, a2: float = 0.1, m: int = 3, n: int = 5,
                 gamma_o: float = 0.2):
        _set_ftsmdo_gains(self, a1, a2, m, n, gamma_o)
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next estimate() re-initialises ẑ2 = z2."""
        self.initialized = 0.0
        self.zhat = 0.0
        self.ud_hat = 0.0
        self.s = 0.0

    def estimate(self, z2: float) -> float:
        """Return Ûd_k for the measured z2_k (SPEC §5.2a); the first call sets ẑ2_0 = z2_0."""
        z2 = float(z2)
        if not self.initialized:
            self.initialized = 1.0
            self.zhat = z2
        s = z2 - self.zhat
        self.s = s
        self.ud_hat = self.a1 * s + self.a2 * sig(s, self.expo) + self.gamma_o * sgn(s)
        return self.ud_hat

    def advance(self, U_applied: float, h: float) -> None:
        """ẑ2 ← ẑ2 + h(U_k + Ûd_k) (SPEC §5.2a)."""
        if not self.initialized:
            return
        self.zhat = self.zhat + float(h) * (float(U_applied) + self.ud_hat)


class SMDO(_Base):
    """Ordinary sliding-mode disturbance observer (P52), explicit Euler (SPEC §5.1, §5.2, §11).

    ::

        s_k = z2_k − ẑ2_k,   raw_k = γ_o sgn(s_k),   ẑ2_{k+1} = ẑ2_k + h(U_k + raw_k)

    The raw estimate is a ±γ_o switching signal; it is an estimate only after low-pass filtering
    (equivalent control).  With ``lpf_tau`` > 0 [s] the returned Ûd is the output of the first-order
    filter τ·dÛd/dt = raw − Ûd, discretised exactly for a held input:
    ``Ûd_k = Ûd_{k−1} + (1 − e^{−h/τ})(raw_k − Ûd_{k−1})`` (Ûd_{−1} = 0).
    ``lpf_tau = 0`` returns the raw switching signal.  Needs γ_o > sup|Ud| (else it diverges).
    """

    _STATE = ("initialized", "zhat", "raw", "uf_prev", "ud_hat", "h", "s")

    def __init__(self, gamma_o: float = 2.1, lpf_tau: float = 0.0):
        self.gamma_o = _check_pos("gamma_o", gamma_o)
        lpf_tau = float(lpf_tau)
        if not (lpf_tau >= 0.0) or math.isinf(lpf_tau):
            raise ValueError(f"observer: smdo_lpf_tau = {lpf_tau!r} must be >= 0 (SPEC §11)")
        self.lpf_tau = lpf_tau
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next estimate() re-initialises ẑ2 = z2."""
        self.initialized = 0.0
        self.zhat = 0.0
        self.raw = 0.0
        self.uf_prev = 0.0   # filtered estimate of the previous step
        self.ud_hat = 0.0
        self.h = 0.0
        self.s = 0.0

    def estimate(self, z2: float) -> float:
        """Return Ûd_k (raw or low-pass filtered) for the measured z2_k (SPEC §5.1 P52)."""
        z2 = float(z2)
        if not self.initialized:
            self.initialized = 1.0
            self.zhat = z2
        s = z2 - self.zhat
        self.s = s
        self.raw = self.gamma_o * sgn(s)
        if self.lpf_tau > 0.0:
            if self.h > 0.0:
                g = -math.expm1(-self.h / self.lpf_tau)
                self.ud_hat = self.uf_prev + g * (self.raw - self.uf_prev)
            else:
                self.ud_hat = self.uf_prev
        else:
            self.ud_hat = self.raw
        return self.ud_hat

    def advance(self, U_applied: float, h: float) -> None:
        """ẑ2 ← ẑ2 + h(U_k + raw_k); commits the filter state (SPEC §5.2)."""
        if not self.initialized:
            return
        self.h = float(h)
        self.zhat = self.zhat + self.h * (float(U_applied) + self.raw)
        self.uf_prev = self.ud_hat


def eso_matrices(omega0: float, h: float) -> tuple[tuple[float, float, float, float],
                                                  tuple[float, float, float, float]]:
    """Exact ZOH matrices Φ = e^{Ah}, Γ = A⁻¹(Φ − I)B of the ESO (SPEC §5.2c).

    A = [[−ϖ1, 1], [−ϖ2, 0]], B = [[1, ϖ1], [0, ϖ2]], ϖ1 = 2ω0, ϖ2 = ω0² (double pole at −ω0).
    ω0 in rad/s, h in s.  Returns (Φ11, Φ12, Φ21, Φ22), (Γ11, Γ12, Γ21, Γ22) row-major.
    """
    w = float(omega0)
    h = float(h)
    ex = math.exp(-w * h)
    f11 = ex * (1.0 - w * h)
    f12 = ex * h
    f21 = -ex * w * w * h
    f22 = ex * (1.0 + w * h)
    # M = Φ − I; A⁻¹ = (1/ω0²) [[0, −1], [ω0², −2ω0]]
    m11, m12, m21, m22 = f11 - 1.0, f12, f21, f22 - 1.0
    w2 = w * w
    # N = A⁻¹ M
    n11 = -m21 / w2
    n12 = -m22 / w2
    n21 = m11 - 2.0 * m21 / w
    n22 = m12 - 2.0 * m22 / w
    # Γ = N B, B = [[1, 2ω0], [0, ω0²]]
    g11 = n11
    g12 = n11 * 2.0 * w + n12 * w2
    g21 = n21
    g22 = n21 * 2.0 * w + n22 * w2
    return (f11, f12, f21, f22), (g11, g12, g21, g22)


class ESO(_Base):
    """Linear extended-state observer, exact ZOH discretisation (SPEC §5.1 sec 6.1 ESO, §5.2c).

    ::

        x = [x̂2, Ûd],  Ûd_k = x_k[1],  x_{k+1} = Φ x_k + Γ [U_k, z2_k]ᵀ
        ϖ1 = 2ω0, ϖ2 = ω0²   (ω0 [rad/s], default 5)

    Initialisation: by default the first estimate() sets x̂2 = z2_0, Ûd = 0, like the SMDOs.  With
    ``zero_init=True`` the literal SPEC §5.2c x_0 = 0 is used (identical when z2_0 = 0, as in the
    §11 harnesses).  Φ, Γ are cached per h.  Residual to a ramp disturbance ≈ 2|U̇d|/ω0.
    """

    _STATE = ("initialized", "x1", "x2", "z2")

    def __init__(self, omega0: float = 5.0, zero_init: bool = False):
        self.omega0 = _check_pos("eso_omega0", omega0)
        self.zero_init = bool(zero_init)
        self._cache_h = None
        self._phi = None
        self._gam = None
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next estimate() re-initialises."""
        self.initialized = 0.0
        self.x1 = 0.0   # x̂2
        self.x2 = 0.0   # Ûd
        self.z2 = 0.0   # measurement of the current step (held input of the next advance)

    def matrices(self, h: float):
        """Cached (Φ, Γ) for step h (SPEC §5.2c); see eso_matrices."""
        if h != self._cache_h:
            self._phi, self._gam = eso_matrices(self.omega0, h)
            self._cache_h = h
        return self._phi, self._gam

    def estimate(self, z2: float) -> float:
        """Return Ûd_k = x_k[1]; stores z2_k for the following advance (SPEC §5.2c)."""
        z2 = float(z2)
        if not self.initialized:
            self.initialized = 1.0
            self.x1 = 0.0 if self.zero_init else z2
            self.x2 = 0.0
        self.z2 = z2
        return self.x2

    def advance(self, U_applied: float, h: float) -> None:
        """x ← Φx + Γ[U_k, z2_k]ᵀ (SPEC §5.2c)."""
        if not self.initialized:
            return
        (f11, f12, f21, f22), (g11, g12, g21, g22) = self.matrices(float(h))
        U = float(U_applied)
        x1, x2, z2 = self.x1, self.x2, self.z2
        self.x1 = f11 * x1 + f12 * x2 + g11 * U + g12 * z2
        self.x2 = f21 * x1 + f22 * x2 + g21 * U + g22 * z2

    @property
    def ud_hat(self) -> float:
        """Current estimate Ûd = x[1] [unit/s²]."""
        return self.x2


class NoObserver(_Base):
    """No disturbance estimation: Ûd ≡ 0 (SPEC §5, 'none')."""

    _STATE = ()

    def reset(self) -> None:
        """Nothing to reset."""

    def estimate(self, z2: float) -> float:
        """Always 0."""
        return 0.0

    def advance(self, U_applied: float, h: float) -> None:
        """Nothing to advance."""

    ud_hat = 0.0


_GAIN_KEYS = {
    "ftsmdo_implicit": ("a1", "a2", "m", "n", "gamma_o"),
    "ftsmdo_explicit": ("a1", "a2", "m", "n", "gamma_o"),
    "smdo": ("gamma_o", "lpf_tau"),
    "eso": ("omega0", "zero_init"),
    "none": (),
}
_ALL_KEYS = {"a1", "a2", "m", "n", "gamma_o", "lpf_tau", "omega0", "zero_init"}


def make_observer(name: str = "ftsmdo_implicit", **gains):
    """Build one scalar observer by name (SPEC §5.2).

    ``name`` ∈ 'ftsmdo_implicit' (default) | 'ftsmdo_explicit' | 'smdo' | 'eso' | 'none'.
    Accepted gain keywords: a1, a2, m, n, gamma_o, lpf_tau, omega0, zero_init; keywords that
    the chosen observer does not use are ignored (so one gain set can build any observer),
    unknown keywords raise TypeError.  Missing gains take the class defaults.
    """
    unknown = set(gains) - _ALL_KEYS
    if unknown:
        raise TypeError(f"make_observer: unknown gain(s) {sorted(unknown)}; accepted: {sorted(_ALL_KEYS)}")
    if name not in _GAIN_KEYS:
        raise ValueError(f"observer = {name!r} is not one of {OBSERVER_NAMES} (SPEC §5.2)")
    kw = {k: gains[k] for k in _GAIN_KEYS[name] if k in gains and gains[k] is not None}
    if name == "ftsmdo_implicit":
        return ImplicitFTSMDO(**kw)
    if name == "ftsmdo_explicit":
        return ExplicitFTSMDO(**kw)
    if name == "smdo":
        return SMDO(**kw)
    if name == "eso":
        return ESO(**kw)
    return NoObserver()
