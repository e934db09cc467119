"""Leader–follower over an acoustic link (SPEC §13.1): the link's packet schedule and loss draws,
the follower's prediction between packets, the C² blend at an arrival and the slot in the
leader's course frame.  Pure math, no FMI imports; the FMUs AcousticLink and FollowerReference
(fmu_src/models) and their C twins (fmu_src/native/acoustic_link, follower_reference) run
exactly these operations in this order (bit-identical outputs).

Discrete time.  The link knows the leader's state only at communication points: packet k (due at
t_k = first_send + k·period) is sent at the first communication point t ≥ t_k (within
``time_tol(t)``) with the state at t, and its send time is that t.  It arrives at
t + latency (+ ‖p_rx(t) − p_L(t)‖ / sound_speed with ``range_delay``) unless it is lost, and is
delivered at the first communication point ≥ its arrival.  Loss: one draw per packet from a
splitmix64 stream seeded with the receiver's ``seed`` (``u = (x >> 11)·2⁻⁵³``, lost if u < loss).

Units: m, s, rad; the leader state tuple is (x, y, z, θ, ψ, ẋ, ẏ, ż, θ̇, ψ̇).
A predicted leader tuple Π is four channels (x, y, z, χ), each [value, d/dt, d²/dt², d³/dt³].
"""
from __future__ import annotations

import math

from .reference import HelixPath, _atan2_derivs, wrap_angle

__all__ = ["SplitMix64", "time_tol", "quantize", "AcousticLinkCore", "MAX_IN_FLIGHT",
           "packet_prediction", "helix_prediction", "blend_weights", "blend", "slot_reference",
           "FollowerCore", "slot_error"]

MASK64 = 0xFFFFFFFFFFFFFFFF
#: packets in flight at once (sent, neither lost nor delivered) a link holds at most
MAX_IN_FLIGHT = 1024
#: the sinc(x) = sin(x)/x of the prediction uses 1 − x²/6 below this |x|
SINC_SERIES = 1e-4


class SplitMix64:
    """splitmix64 (Steele, Lea, Flood 2014): 64-bit state, ``next()`` -> uint64, ``uniform()`` ->
    [0, 1) with 53 bits.  The state starts at ``seed`` taken modulo 2⁶⁴ (two's complement for a
    negative seed)."""

    def __init__(self, seed: int):
        self.state = int(seed) & MASK64

    def next(self) -> int:
        self.state = (self.state + 0x9E3779B97F4A7C15) & MASK64
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
        return z ^ (z >> 31)

    def uniform(self) -> float:
        return (self.next() >> 11) * (1.0 / 9007199254740992.0)


def time_tol(t: float) -> float:
    """Tolerance of the time comparisons (a send or arrival time within it counts as reached)."""
    return 1e-9 * max(1.0, abs(t))


def quantize(v: float, q: float) -> float:
    """v rounded to a multiple of q (half up); q <= 0: v unchanged."""
    if q > 0.0:
        return math.floor(v / q + 0.5) * q
    return v


class AcousticLinkCore:
    """One receiver's link (SPEC §13.1): :meth:`step` sends the packets due at t and delivers
    those arriving by t + h; ``held`` is the newest packet received, (send time, 10 values) or
    None; ``sent``, ``received``, ``lost`` count packets."""

    def __init__(self, period=2.0, latency=0.5, range_delay=True, sound_speed=1500.0, loss=0.2,
                 seed=1, first_send=0.0, quantize_position=0.0, quantize_angle=0.0):
        self.period = float(period)
        self.latency = float(latency)
        self.range_delay = bool(range_delay)
        self.sound_speed = float(sound_speed)
        self.loss = float(loss)
        self.first_send = float(first_send)
        self.qp = float(quantize_position)
        self.qa = float(quantize_angle)
        self.rng = SplitMix64(seed)
        self.k = 0                 # index of the next packet to send
        self.pending = []          # [arrival, send time, values] in send order
        self.held = None
        self.sent = self.received = self.lost = 0

    @staticmethod
    def check(period, latency, sound_speed, loss, quantize_position, quantize_angle):
        """The parameter problems (one message each; empty when valid)."""
        out = []
        if not period > 0.0:
            out.append(f"parameter period = {period!r} s must be > 0 (SPEC §13.1)")
        if not latency >= 0.0:
            out.append(f"parameter latency = {latency!r} s must be >= 0 (SPEC §13.1)")
        if not sound_speed > 0.0:
            out.append(f"parameter sound_speed = {sound_speed!r} m/s must be > 0 (SPEC §13.1)")
        if not 0.0 <= loss <= 1.0:
            out.append(f"parameter loss = {loss!r} must be in [0, 1] (SPEC §13.1)")
        if not quantize_position >= 0.0:
            out.append(f"parameter quantize_position = {quantize_position!r} m must be >= 0")
        if not quantize_angle >= 0.0:
            out.append(f"parameter quantize_angle = {quantize_angle!r} rad must be >= 0")
        return out

    def _packet(self, leader):
        qp, qa = self.qp, self.qa
        return [quantize(leader[0], qp), quantize(leader[1], qp), quantize(leader[2], qp),
                quantize(leader[3], qa), quantize(leader[4], qa),
                leader[5], leader[6], leader[7], leader[8], leader[9]]

    def step(self, t: float, h: float, leader, rx):
        """Advance over [t, t + h): ``leader`` the 10 leader values at t, ``rx`` the receiver's
        (x, y, z) at t.  Raises ValueError when more than MAX_IN_FLIGHT packets are in flight."""
        tt = t + time_tol(t)
        while self.first_send + self.k * self.period <= tt:
            self.k += 1
            self.sent += 1
            if self.rng.uniform() < self.loss:
                self.lost += 1
                continue
            delay = self.latency
            if self.range_delay:
                dx = rx[0] - leader[0]
                dy = rx[1] - leader[1]
                dz = rx[2] - leader[2]
                delay = delay + math.sqrt(dx * dx + dy * dy + dz * dz) / self.sound_speed
            if len(self.pending) >= MAX_IN_FLIGHT:
                raise ValueError(f"more than {MAX_IN_FLIGHT} packets in flight (latency and "
                                 f"range delay much longer than the period {self.period!r} s)")
            self.pending.append([t + delay, t, self._packet(leader)])
        te = t + h
        te = te + time_tol(te)
        if self.pending:
            keep = []
            for item in self.pending:
                if item[0] <= te:
                    self.received += 1
                    if self.held is None or item[1] > self.held[0]:
                        self.held = (item[1], list(item[2]))
                else:
                    keep.append(item)
            self.pending = keep

    def state(self):
        return {"k": self.k, "rng": self.rng.state, "pending": [list(p) for p in self.pending],
                "held": None if self.held is None else [self.held[0], list(self.held[1])],
                "counts": [self.sent, self.received, self.lost]}

    def restore(self, st):
        self.k = st["k"]
        self.rng.state = st["rng"]
        self.pending = [[p[0], p[1], list(p[2])] for p in st["pending"]]
        self.held = None if st["held"] is None else (st["held"][0], list(st["held"][1]))
        self.sent, self.received, self.lost = st["counts"]


# ------------------------------------------------------------------------------ prediction

def course_of(psi: float, x_dot: float, y_dot: float) -> float:
    """Course over ground atan2(ẏ, ẋ) on the branch nearest the continuous heading ψ (ψ itself
    when the horizontal speed is zero)."""
    if x_dot == 0.0 and y_dot == 0.0:
        return psi
    return psi + wrap_angle(math.atan2(y_dot, x_dot) - psi)


def packet_prediction(pk, age: float):
    """Π of the packet values ``pk`` (x, y, z, θ, ψ, ẋ, ẏ, ż, θ̇, ψ̇) ``age`` s after its send time
    (SPEC §13.1: constant speed V and turn rate ω̂ = ψ̇).  The position uses
    (V/ω̂)(sin χ − sin χ_k) = V·a·sinc(ω̂a/2)·cos(χ_k + ω̂a/2) (and the same for the other axis),
    the same number without the cancellation at small ω̂ (ω̂ = 0: the straight line)."""
    V = math.hypot(pk[5], pk[6])
    chi_k = course_of(pk[4], pk[5], pk[6])
    w = pk[9]
    chi = chi_k + w * age
    hh = 0.5 * w * age
    if abs(hh) < SINC_SERIES:
        sinc = 1.0 - hh * hh / 6.0
    else:
        sinc = math.sin(hh) / hh
    r = V * age * sinc
    cm = chi_k + hh
    c = math.cos(chi)
    s = math.sin(chi)
    Vw = V * w
    Vww = Vw * w
    px = [pk[0] + r * math.cos(cm), V * c, -Vw * s, -Vww * c]
    py = [pk[1] + r * math.sin(cm), V * s, Vw * c, -Vww * s]
    pz = [pk[2] + pk[7] * age, pk[7], 0.0, 0.0]
    pc = [chi, w, 0.0, 0.0]
    return [px, py, pz, pc]


def helix_prediction(path: HelixPath, t: float):
    """Π of §2's virtual leader at t: the helix point and its course ψ_L = atan2(ẏ_L, ẋ_L)
    (continuous, near path.heading(t)), with the derivatives of formation_reference."""
    p, v, ac, jk, sn = path.derivs(t, 4)
    a0, a1, a2, a3 = v[1], ac[1], jk[1], sn[1]
    b0, b1, b2, b3 = v[0], ac[0], jk[0], sn[0]
    N = a1 * b0 - a0 * b1
    D = a0 * a0 + b0 * b0
    Nd = a2 * b0 - a0 * b2
    Dd = 2.0 * (a0 * a1 + b0 * b1)
    Ndd = a3 * b0 + a2 * b1 - a1 * b2 - a0 * b3
    Ddd = 2.0 * (a1 * a1 + a0 * a2 + b1 * b1 + b0 * b2)
    psiL1 = N / D
    num2 = Nd * D - N * Dd
    psiL2 = num2 / (D * D)
    psiL3 = (Ndd * D - N * Ddd) / (D * D) - 2.0 * num2 * Dd / (D * D * D)
    href = path.heading(t)
    psiL = href + wrap_angle(math.atan2(a0, b0) - href)
    return [[p[0], v[0], ac[0], jk[0]], [p[1], v[1], ac[1], jk[1]],
            [p[2], v[2], ac[2], jk[2]], [psiL, psiL1, psiL2, psiL3]]


def blend_weights(s: float, T_b: float):
    """β(s) = 1 − (10s³ − 15s⁴ + 6s⁵) and its time derivatives β′/T_b, β″/T_b², β‴/T_b³
    (s in [0, 1]; SPEC §13.1)."""
    s2 = s * s
    b0 = 1.0 - s2 * s * (10.0 - 15.0 * s + 6.0 * s2)
    u = 1.0 - s
    d1 = -30.0 * s2 * u * u
    d2 = -60.0 * s * u * (1.0 - 2.0 * s)
    d3 = -60.0 * (1.0 - 6.0 * s + 6.0 * s2)
    return b0, d1 / T_b, d2 / (T_b * T_b), d3 / (T_b * T_b * T_b)


def blend(old, new, s: float, T_b: float):
    """Π = Π_new + β(s)(Π_old − Π_new), derivatives by the product rule; the χ difference is
    wrapped to (−π, π]."""
    b0, b1, b2, b3 = blend_weights(s, T_b)
    out = []
    for ch in range(4):
        o, n = old[ch], new[ch]
        e0 = o[0] - n[0]
        if ch == 3:
            e0 = wrap_angle(e0)
        e1 = o[1] - n[1]
        e2 = o[2] - n[2]
        e3 = o[3] - n[3]
        out.append([n[0] + b0 * e0,
                    n[1] + b1 * e0 + b0 * e1,
                    n[2] + b2 * e0 + 2.0 * b1 * e1 + b0 * e2,
                    n[3] + b3 * e0 + 3.0 * b2 * e1 + 3.0 * b1 * e2 + b0 * e3])
    return out


def slot_reference(P, a: float, b: float):
    """z1d, z2d, z̈1d (SPEC §2's order x y z θ ψ) of the slot (a, b) in the course frame of the
    predicted leader Π: p_d = p̂ + Rz(χ)[a, b]ᵀ, z_d = ẑ; attitude from the desired path (§2).
    A slot at rest (ẋ_d = ẏ_d = 0 exactly: a packet from a leader at rest) has ψ_d = χ and
    θ_d = 0, where §2's atan2 forms are undefined."""
    px, py, pz, pc = P
    chi, w1, w2, w3 = pc
    c = math.cos(chi)
    s = math.sin(chi)
    qx = c * a - s * b
    qy = s * a + c * b
    Sqx, Sqy = -qy, qx
    k1 = w3 - w1 * w1 * w1
    k3 = -3.0 * w1 * w2
    pd = (px[0] + qx, py[0] + qy, pz[0])
    vd = (px[1] + w1 * Sqx, py[1] + w1 * Sqy, pz[1])
    ad = (px[2] + w2 * Sqx - w1 * w1 * qx, py[2] + w2 * Sqy - w1 * w1 * qy, pz[2])
    jd = (px[3] + k1 * Sqx + k3 * qx, py[3] + k1 * Sqy + k3 * qy, pz[3])
    if vd[0] == 0.0 and vd[1] == 0.0:
        # a slot at rest (a packet of a leader at rest): the course's heading, level pitch
        return ([pd[0], pd[1], pd[2], 0.0, chi], [vd[0], vd[1], vd[2], 0.0, w1],
                [ad[0], ad[1], ad[2], 0.0, w2])
    psi_raw, psi1, psi2 = _atan2_derivs((vd[1], ad[1], jd[1]), (vd[0], ad[0], jd[0]))
    psi_d = chi + wrap_angle(psi_raw - chi)
    hxy = math.hypot(vd[0], vd[1])
    g1 = vd[0] * ad[0] + vd[1] * ad[1]
    h1 = g1 / hxy
    h2 = (ad[0] * ad[0] + vd[0] * jd[0] + ad[1] * ad[1] + vd[1] * jd[1]) / hxy \
        - g1 * g1 / (hxy * hxy * hxy)
    th, th1, th2 = _atan2_derivs((-vd[2], -ad[2], -jd[2]), (hxy, h1, h2))
    return ([pd[0], pd[1], pd[2], th, psi_d], [vd[0], vd[1], vd[2], th1, psi1],
            [ad[0], ad[1], ad[2], th2, psi2])


class FollowerCore:
    """The follower's reference (SPEC §13.1): :meth:`step` takes the link's newest packet at t
    and returns the slot reference at t + h.  Sources: None = §2's virtual leader (before the
    first packet), else a packet (send time, 10 values).  A packet newer than the one in use
    starts a blend from the source in use (a blend in progress ends at once)."""

    def __init__(self, path: HelixPath, a: float, b: float, blend_time: float):
        self.path = path
        self.a = float(a)
        self.b = float(b)
        self.T_b = float(blend_time)
        self.new = None         # source in use
        self.old = None         # source blended from (with blending)
        self.blending = False
        self.t_a = 0.0

    def source(self, src, t):
        if src is None:
            return helix_prediction(self.path, t)
        return packet_prediction(src[1], t - src[0])

    def leader(self, t: float):
        """The predicted (blended) leader Π at t."""
        new = self.source(self.new, t)
        if self.blending:
            s = (t - self.t_a) / self.T_b
            if s < 1.0:
                return blend(self.source(self.old, t), new, s, self.T_b)
            self.blending = False
            self.old = None
        return new

    def receive(self, t: float, L_time: float, values):
        """The link's outputs at t: a packet newer than the one in use starts its blend at t."""
        if L_time >= 0.0 and (self.new is None or L_time > self.new[0]):
            if self.T_b > 0.0:
                self.old = self.new
                self.blending = True
                self.t_a = t
            self.new = (L_time, list(values))

    def step(self, t: float, h: float, L_time: float, values):
        """Returns (z1d, z2d, z̈1d, age) at t + h; age = t + h − send time of the packet in use,
        −1 before the first packet."""
        self.receive(t, L_time, values)
        te = t + h
        out = slot_reference(self.leader(te), self.a, self.b)
        age = -1.0 if self.new is None else te - self.new[0]
        return out[0], out[1], out[2], age

    def initial(self, t: float):
        """The outputs at the start time (virtual slot)."""
        z1, z2, z3 = slot_reference(self.leader(t), self.a, self.b)
        return z1, z2, z3, -1.0

    def state(self):
        def src(x):
            return None if x is None else [x[0], list(x[1])]
        return {"new": src(self.new), "old": src(self.old), "blending": self.blending,
                "t_a": self.t_a}

    def restore(self, st):
        def src(x):
            return None if x is None else (x[0], list(x[1]))
        self.new = src(st["new"])
        self.old = src(st["old"])
        self.blending = st["blending"]
        self.t_a = st["t_a"]


def slot_error(p_i, p_L, chi_L: float, a: float, b: float) -> float:
    """e_slot = ‖p_i − (p_L + Rz(χ_L)[a, b, 0]ᵀ)‖ against the actual leader (SPEC §13.1)."""
    c = math.cos(chi_L)
    s = math.sin(chi_L)
    dx = p_i[0] - (p_L[0] + c * a - s * b)
    dy = p_i[1] - (p_L[1] + s * a + c * b)
    dz = p_i[2] - p_L[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)
