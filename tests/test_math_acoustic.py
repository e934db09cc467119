"""Leader–follower over an acoustic link — SPEC §13.1: the link's schedule, delay and loss draws,
the prediction between packets, the C² blend, the slot in the course frame."""
import math

import pytest

from pppauv_cosim.fmu_src.pppmath.acoustic import (
    AcousticLinkCore, FollowerCore, SplitMix64, blend, blend_weights, helix_prediction,
    packet_prediction, quantize, slot_error, slot_reference)
from pppauv_cosim.fmu_src.pppmath.reference import HelixPath, formation_reference, slot_offset

PATH = HelixPath()
A, B = slot_offset(5.0, math.pi / 4, 1)


def helix_state(t, path=PATH):
    """The 10 plant outputs of a vehicle exactly on the helix (ψ = course)."""
    P = helix_prediction(path, t)
    return [P[0][0], P[1][0], P[2][0], 0.0, P[3][0], P[0][1], P[1][1], P[2][1], 0.0, P[3][1]]


def test_splitmix64_reference_values():
    r = SplitMix64(1234567)       # the reference implementation's published first outputs
    assert [r.next() for _ in range(5)] == [6457827717110365317, 3203168211198807973,
                                            9817491932198370423, 4593380528125082431,
                                            16408922859458223821]
    u = SplitMix64(7)
    xs = [u.uniform() for _ in range(1000)]
    assert all(0.0 <= x < 1.0 for x in xs) and 0.45 < sum(xs) / 1000 < 0.55
    assert SplitMix64(-1).state == 2 ** 64 - 1


def test_quantize():
    assert quantize(1.26, 0.5) == 1.5 and quantize(-1.26, 0.5) == -1.5 and quantize(0.7, 0.0) == 0.7
    assert quantize(0.25, 0.5) == 0.5          # half up


@pytest.mark.parametrize("age", [0.0, 0.3, 2.0, 10.0, 60.0])
def test_prediction_of_a_circle_is_exact(age):
    """Constant speed and turn rate: a packet from the helix predicts the helix itself."""
    tk = 137.0
    P = packet_prediction(helix_state(tk), age)
    H = helix_prediction(PATH, tk + age)
    for ch in range(4):
        for k in range(3 if ch < 3 else 2):
            assert P[ch][k] == pytest.approx(H[ch][k], rel=1e-9, abs=1e-9), (ch, k)


def test_prediction_matches_the_spec_formula_and_the_straight_line():
    pk = [3.0, -2.0, 1.0, 0.0, 0.4, 0.9 * math.cos(0.5), 0.9 * math.sin(0.5), 0.05, 0.0, 0.02]
    V, chi_k, w = 0.9, 0.5, 0.02
    for a in (0.5, 4.0, 30.0):
        chi = chi_k + w * a
        ref = (3.0 + V / w * (math.sin(chi) - math.sin(chi_k)),
               -2.0 + V / w * (math.cos(chi_k) - math.cos(chi)))
        P = packet_prediction(pk, a)
        assert (P[0][0], P[1][0]) == pytest.approx(ref, abs=1e-12)
        assert P[2][0] == pytest.approx(1.0 + 0.05 * a) and P[3][0] == pytest.approx(chi)
    straight = list(pk)
    straight[9] = 0.0
    P = packet_prediction(straight, 7.0)
    assert (P[0][0], P[1][0]) == pytest.approx((3.0 + 6.3 * math.cos(0.5), -2.0 + 6.3 * math.sin(0.5)),
                                               abs=1e-12)
    tiny = list(pk)
    tiny[9] = 1e-9                # series branch of the sinc: off the line by ½Vω̂a² at most
    assert packet_prediction(tiny, 7.0)[0][0] == pytest.approx(P[0][0], abs=0.5 * 0.9e-9 * 49)
    assert packet_prediction(tiny, 7.0)[0][0] != P[0][0]


def _fd_check(fun, t, h=1e-4, tol=1e-6):
    """Every derivative entry of the tuple fun(t) is the central difference of the entry before."""
    lo, hi, mid = fun(t - h), fun(t + h), fun(t)
    for ch in range(4):
        for k in range(1, 4):
            fd = (hi[ch][k - 1] - lo[ch][k - 1]) / (2 * h)
            assert mid[ch][k] == pytest.approx(fd, abs=tol * max(1.0, abs(fd))), (ch, k)


def test_derivatives_of_prediction_and_blend():
    pk = [3.0, -2.0, 1.0, 0.0, 0.4, 0.3, 0.8, 0.05, 0.0, 0.03]
    _fd_check(lambda a: packet_prediction(pk, a), 3.0)
    old = lambda t: helix_prediction(PATH, t)          # noqa: E731
    new = lambda t: packet_prediction(pk, t - 10.0)    # noqa: E731
    T_b = 1.5
    for s in (0.1, 0.5, 0.9):
        t = 12.0 + s * T_b
        _fd_check(lambda tt: blend(old(tt), new(tt), (tt - 12.0) / T_b, T_b), t)


def test_blend_polynomial_is_c2_at_both_ends():
    assert blend_weights(0.0, 2.0) == (1.0, 0.0, 0.0, -60.0 / 8.0)
    b1 = blend_weights(1.0, 2.0)
    assert b1[:3] == (0.0, 0.0, 0.0) and b1[3] == pytest.approx(-60.0 / 8.0)
    assert blend_weights(0.5, 1.0)[0] == pytest.approx(0.5)
    old = [[1.0, 2.0, 3.0, 4.0]] * 3 + [[3.1, 0.1, 0.0, 0.0]]
    new = [[0.0, 0.0, 0.0, 0.0]] * 3 + [[-3.1, 0.0, 0.0, 0.0]]
    assert blend(old, new, 0.0, 1.0)[0] == [1.0, 2.0, 3.0, 4.0 - 60.0]
    assert blend(old, new, 1.0, 1.0)[0] == [0.0, 0.0, 0.0, -60.0]     # C², not C³
    # χ: the difference is wrapped (3.1 − (−3.1) is −0.083 across ±π, not 6.2)
    assert blend(old, new, 0.0, 1.0)[3][0] == pytest.approx(-3.1 + (6.2 - 2 * math.pi))


@pytest.mark.parametrize("t", [0.0, 250.0, 1499.0])
def test_virtual_slot_is_formation_reference(t):
    got = slot_reference(helix_prediction(PATH, t), A, B)
    ref = formation_reference(t, PATH, A, B)
    for g, r in zip(got, ref):
        assert g == pytest.approx(r, rel=1e-10, abs=1e-12)


def _outputs(core, t0, n, h, packets):
    """Drive a FollowerCore with a link delivering ``packets`` {delivery step: (L_time, vals)}."""
    held = (-1.0, [0.0] * 10)
    rows = []
    for m in range(n):
        held = packets.get(m, held)
        rows.append(core.step(t0 + m * h, h, held[0], held[1]))
    return rows


def test_follower_virtual_before_the_first_packet_then_blended_c2():
    h, T_b = 0.01, 1.0
    core = FollowerCore(PATH, A, B, T_b)
    # the leader 0.4 m off the path and slower: a visible switch from the virtual slot
    st = helix_state(10.0)
    st[0] += 0.4
    st[5] *= 0.9
    st[6] *= 0.9
    rows = _outputs(core, 0.0, 1500, h, {1050: (10.0, st)})
    ref = formation_reference(5.0, PATH, A, B)
    assert rows[499][0] == pytest.approx(ref[0], abs=1e-12) and rows[499][3] == -1.0
    assert rows[1049][3] == -1.0 and rows[1050][3] == pytest.approx(0.51)
    # after the blend: the packet's prediction exactly
    fin = slot_reference(packet_prediction(st, 15.0 - 10.0), A, B)
    assert rows[1499][0] == pytest.approx(fin[0], abs=1e-12)
    assert abs(rows[1499][0][0] - formation_reference(15.0, PATH, A, B)[0][0]) > 0.1
    # position, velocity, acceleration continuous across the arrival: per step they change by
    # at most h times the blend's largest slope of the next derivative (Δ = 0.4 m over T_b = 1 s:
    # |β'| <= 1.875, |β''| <= 5.78, |β'''| <= 60 per s^k), against the 0.4 m jump of T_b = 0
    for m in range(1040, 1160):
        for k in (0, 1):
            d = abs(rows[m + 1][0][k] - rows[m][0][k])
            dv = abs(rows[m + 1][1][k] - rows[m][1][k])
            da = abs(rows[m + 1][2][k] - rows[m][2][k])
            assert d < 1.2 * h and dv < 3.0 * h and da < 30.0 * h, (m, k, d, dv, da)


def test_follower_blend_zero_switches_at_once_and_new_packet_ends_a_blend():
    h = 0.01
    st = helix_state(10.0)
    st[0] += 0.4
    core = FollowerCore(PATH, A, B, 0.0)
    rows = _outputs(core, 0.0, 1100, h, {1050: (10.0, st)})
    assert abs(rows[1050][0][0] - rows[1049][0][0]) > 0.3
    assert rows[1050][0] == pytest.approx(slot_reference(packet_prediction(st, 10.51 - 10.0),
                                                         A, B)[0], abs=1e-12)
    core = FollowerCore(PATH, A, B, 2.0)
    st2 = helix_state(11.0)
    rows = _outputs(core, 0.0, 1200, h, {1050: (10.0, st), 1100: (11.0, st2)})
    # the second packet ends the first blend: from then on it blends packet 1 -> packet 2
    assert core.old is not None and core.old[0] == 10.0 and core.new[0] == 11.0


def test_link_schedule_delivery_and_counts():
    h = 0.01
    link = AcousticLinkCore(period=2.0, latency=0.5, range_delay=True, loss=0.0, seed=3)
    got = []
    for m in range(1000):          # 10 s
        t = m * h
        leader = helix_state(t)
        rx = [leader[0] + 30.0, leader[1], leader[2]]      # 30 m away: 0.02 s range delay
        link.step(t, h, leader, rx)
        if link.held is not None and (not got or got[-1][1] != link.held[0]):
            got.append((round(t + h, 9), link.held[0]))
    # sent at 0, 2, 4, 6, 8; arrives 0.52 s later, delivered at the first point >= that
    assert got == [(0.52, 0.0), (2.52, 2.0), (4.52, 4.0), (6.52, 6.0), (8.52, 8.0)]
    assert (link.sent, link.received, link.lost) == (5, 5, 0)


def test_link_loss_rate_seeds_and_quantization():
    def run(loss, seed, n=20000):
        link = AcousticLinkCore(period=0.01, latency=0.0, range_delay=False, loss=loss, seed=seed)
        for m in range(n):
            link.step(m * 0.01, 0.01, [0.0] * 10, [0.0] * 3)
        return link
    assert run(0.0, 1).lost == 0 and run(1.0, 1).received == 0
    a, b = run(0.2, 1), run(0.2, 2)
    assert a.sent == a.received + a.lost == 20000
    assert 0.19 < a.lost / a.sent < 0.21 and a.lost != b.lost
    assert run(0.2, 1).lost == a.lost                   # seeded: reproducible
    link = AcousticLinkCore(period=1.0, latency=0.0, range_delay=False, loss=0.0,
                            quantize_position=0.5, quantize_angle=0.1)
    link.step(0.0, 0.01, [1.3, -0.2, 7.74, 0.04, 1.26, 0.11, 0.2, 0.3, 0.4, 0.5], [0.0] * 3)
    assert link.held[1] == pytest.approx([1.5, 0.0, 7.5, 0.0, 1.3, 0.11, 0.2, 0.3, 0.4, 0.5])


def test_link_discards_an_older_packet_arriving_later():
    h = 0.01
    link = AcousticLinkCore(period=1.0, latency=0.0, range_delay=True, sound_speed=1.0, loss=0.0)
    leader = [0.0] * 10
    link.step(0.0, h, leader, [1.5, 0.0, 0.0])      # arrives at 1.5
    for m in range(1, 100):
        link.step(m * h, h, leader, [1.5, 0.0, 0.0])
    link.step(1.0, h, leader, [0.2, 0.0, 0.0])      # sent at 1.0, arrives at 1.2
    for m in range(101, 200):
        link.step(m * h, h, leader, [0.2, 0.0, 0.0])
    assert link.held[0] == 1.0 and link.received == 2   # the packet of t = 0 came later: dropped


def test_parameter_checks():
    assert AcousticLinkCore.check(2.0, 0.5, 1500.0, 0.2, 0.0, 0.0) == []
    bad = AcousticLinkCore.check(0.0, -1.0, 0.0, 1.5, -1.0, -1.0)
    assert len(bad) == 6 and "loss = 1.5 must be in [0, 1]" in bad[3]


def test_slot_error():
    assert slot_error((A, B, 2.0), (0.0, 0.0, 2.0), 0.0, A, B) == 0.0
    c, s = math.cos(1.0), math.sin(1.0)
    p = (10 + c * A - s * B, 5 + s * A + c * B + 0.3, 1.4)
    assert slot_error(p, (10.0, 5.0, 1.0), 1.0, A, B) == pytest.approx(0.5)


def test_slot_of_a_leader_at_rest():
    rest = [60.0, 0.0, 0.0, 0.0, 1.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    z1, z2, z3 = slot_reference(packet_prediction(rest, 3.0), A, B)
    c, s = math.cos(1.2), math.sin(1.2)
    assert z1 == pytest.approx([60.0 + c * A - s * B, s * A + c * B, 0.0, 0.0, 1.2])
    assert z2 == [0.0] * 5 and z3 == [0.0] * 5
