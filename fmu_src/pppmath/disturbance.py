"""Lumped disturbances Ud(t) of the paper's scenarios (SPEC §8; paper sec 6.1 and 6.3).

Each channel is a sum of sinusoids ``A sin(ωτ)`` / ``B cos(ωτ)`` with ``τ = t + time_offset``.
Units: Ud in m/s² (x, y, z) and rad/s² (θ, ψ), t in s, ω in rad/s.  Channel order x y z θ ψ.

Profiles:

* ``'none'``    — Ud ≡ 0.
* ``'paper61'`` — Ud1 = u1(sin .02t + cos .05t), Ud2 = u2(sin .03t + cos .03t),
  Ud3 = u3(sin .04t + cos .02t), Ud4 = u4(sin .05t + cos .01t), Ud5 = u5(sin .02t + cos .03t);
  ``amplitudes`` = (u1..u5), default 1 (SPEC §8: the paper does not give u_i).
* ``'paper63'`` — Ud1 = sin .07t + cos .5t, Ud2 = 1.5 sin .03t + 1.2 cos .05t,
  Ud3 = 1.8 sin .01t + cos .06t, Ud4 = sin .05t + 1.4 cos .01t, Ud5 = 2 sin .05t + cos .03t.

``scale`` multiplies every channel.  ``increment`` gives the exact ZOH-step integrals used by the
reference harness (SPEC §11).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Disturbance", "PROFILES"]

PROFILES = ("none", "paper61", "paper63")

# (kind, amplitude, omega): kind 0 = sin, 1 = cos
_P61 = [
    [(0, 1.0, 0.02), (1, 1.0, 0.05)],
    [(0, 1.0, 0.03), (1, 1.0, 0.03)],
    [(0, 1.0, 0.04), (1, 1.0, 0.02)],
    [(0, 1.0, 0.05), (1, 1.0, 0.01)],
    [(0, 1.0, 0.02), (1, 1.0, 0.03)],
]
_P63 = [
    [(0, 1.0, 0.07), (1, 1.0, 0.5)],
    [(0, 1.5, 0.03), (1, 1.2, 0.05)],
    [(0, 1.8, 0.01), (1, 1.0, 0.06)],
    [(0, 1.0, 0.05), (1, 1.4, 0.01)],
    [(0, 2.0, 0.05), (1, 1.0, 0.03)],
]


def _x_minus_sin(x: float) -> float:
    """x − sin x without cancellation (series for small |x|)."""
    if abs(x) < 0.1:
        x2 = x * x
        # x³/6 − x⁵/120 + x⁷/5040 − x⁹/362880 + x¹¹/39916800
        return x * x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5040.0 - x2 * (
            1.0 / 362880.0 - x2 / 39916800.0))))
    return x - math.sin(x)


class Disturbance:
    """Sinusoidal disturbance generator (SPEC §8).

    ``Disturbance(profile='none'|'paper61'|'paper63', amplitudes=(1,)*5, scale=1.0, time_offset=0.0)``.
    ``amplitudes`` (5 values) are the u_i of 'paper61' and ignored otherwise.
    """

    def __init__(self, profile: str = "none", amplitudes=(1.0, 1.0, 1.0, 1.0, 1.0),
                 scale: float = 1.0, time_offset: float = 0.0):
        if profile not in PROFILES:
            raise ValueError(f"disturbance profile = {profile!r} is not one of {PROFILES} (SPEC §8)")
        amps = [float(a) for a in amplitudes]
        if len(amps) != 5:
            raise ValueError(f"disturbance amplitudes: expected 5 values, got {len(amps)} (SPEC §8)")
        self.profile = profile
        self.amplitudes = amps
        self.scale = float(scale)
        self.time_offset = float(time_offset)
        if profile == "paper61":
            base = [[(k, A * amps[i], w) for (k, A, w) in _P61[i]] for i in range(5)]
        elif profile == "paper63":
            base = [list(ch) for ch in _P63]
        else:
            base = [[] for _ in range(5)]
        self.terms = [[(k, self.scale * A, w) for (k, A, w) in ch] for ch in base]

    def value(self, t: float) -> list[float]:
        """Ud(t) per channel [m/s², rad/s²] (SPEC §8)."""
        tau = t + self.time_offset
        out = []
        for ch in self.terms:
            v = 0.0
            for k, A, w in ch:
                v += A * (math.sin(w * tau) if k == 0 else math.cos(w * tau))
            out.append(v)
        return out

    def increment(self, t: float, h: float) -> tuple[list[float], list[float]]:
        """Closed-form ZOH-step integrals per channel (SPEC §11 reference harness).

        Returns ``(I1, I2)`` with ``I1 = ∫_t^{t+h} Ud dτ`` [unit/s] and
        ``I2 = ∫_0^h (h−τ) Ud(t+τ) dτ`` [unit], so that the exact step of ż1 = z2, ż2 = U + Ud with
        U held is ``z2 += U h + I1``, ``z1 += z2 h + U h²/2 + I2``.  Cancellation-free for small ωh.
        """
        tau0 = t + self.time_offset
        I1 = []
        I2 = []
        for ch in self.terms:
            a1 = 0.0
            a2 = 0.0
            for k, A, w in ch:
                if w == 0.0:
                    c = 1.0 if k == 1 else 0.0
                    a1 += A * c * h
                    a2 += A * c * 0.5 * h * h
                    continue
                st = math.sin(w * tau0)
                ct = math.cos(w * tau0)
                x = w * h
                shx = math.sin(0.5 * x)
                re1 = math.sin(x) / w                 # Re ∫_0^h e^{iωτ} dτ
                im1 = 2.0 * shx * shx / w             # Im ∫_0^h e^{iωτ} dτ
                re2 = 2.0 * shx * shx / (w * w)       # Re ∫_0^h (h−τ) e^{iωτ} dτ
                im2 = _x_minus_sin(x) / (w * w)       # Im ∫_0^h (h−τ) e^{iωτ} dτ
                if k == 0:   # sin = Im(e^{iω(t+τ)})
                    a1 += A * (st * re1 + ct * im1)
                    a2 += A * (st * re2 + ct * im2)
                else:        # cos = Re(e^{iω(t+τ)})
                    a1 += A * (ct * re1 - st * im1)
                    a2 += A * (ct * re2 - st * im2)
            I1.append(a1)
            I2.append(a2)
        return I1, I2

    def value_array(self, t) -> np.ndarray:
        """Vectorised value(): array of shape (len(t), 5) (not for hot paths of an FMU)."""
        t = np.asarray(t, dtype=float) + self.time_offset
        out = np.zeros((t.size, 5))
        for i, ch in enumerate(self.terms):
            for k, A, w in ch:
                out[:, i] += A * (np.sin(w * t) if k == 0 else np.cos(w * t))
        return out

    def increment_array(self, t, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised increment() over an array of step start times; two arrays (len(t), 5)."""
        tau = np.asarray(t, dtype=float) + self.time_offset
        I1 = np.zeros((tau.size, 5))
        I2 = np.zeros((tau.size, 5))
        for i, ch in enumerate(self.terms):
            for k, A, w in ch:
                if w == 0.0:
                    if k == 1:
                        I1[:, i] += A * h
                        I2[:, i] += A * 0.5 * h * h
                    continue
                st = np.sin(w * tau)
                ct = np.cos(w * tau)
                x = w * h
                shx = math.sin(0.5 * x)
                re1 = math.sin(x) / w
                im1 = 2.0 * shx * shx / w
                re2 = 2.0 * shx * shx / (w * w)
                im2 = _x_minus_sin(x) / (w * w)
                if k == 0:
                    I1[:, i] += A * (st * re1 + ct * im1)
                    I2[:, i] += A * (st * re2 + ct * im2)
                else:
                    I1[:, i] += A * (ct * re1 - st * im1)
                    I2[:, i] += A * (ct * re2 - st * im2)
        return I1, I2

    def _sup(self, order: int) -> list[float]:
        out = []
        for ch in self.terms:
            by_w: dict[float, list[float]] = {}
            for k, A, w in ch:
                sc = by_w.setdefault(w, [0.0, 0.0])
                sc[k] += A
            tot = 0.0
            for w, (As, Bc) in by_w.items():
                if w == 0.0:
                    tot += abs(Bc) if order == 0 else 0.0
                else:
                    tot += math.hypot(As, Bc) * abs(w) ** order
            out.append(tot)
        return out

    def sup_abs(self) -> list[float]:
        """sup_t |Ud_i(t)| per channel: same-frequency terms combined (√(A²+B²)), then summed over
        distinct frequencies (exact for incommensurate frequencies, else an upper bound; SPEC §5.1)."""
        return self._sup(0)

    def sup_abs_dot(self) -> list[float]:
        """sup_t |U̇d_i(t)| per channel [unit/s³], same construction with ω·amplitude (SPEC §8:
        paper63 gives [0.57, 0.105, 0.078, 0.064, 0.13])."""
        return self._sup(1)
