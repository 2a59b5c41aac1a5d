"""The bed law of DESIGN.md (paper Appendix A): hand-computed points, clamp, signs, wrap, contact memory."""

import json
import math

import numpy as np
import pytest

from somersault_physics.bed import (BedCoefficients, BedContact, bed_reaction, deflection, load_bed,
                                    wrap_angle)

from harness.paths import BED_FILE

PAPER = BedCoefficients()
DEG = 180.0 / math.pi


def reaction(ax=0.0, ay=-0.1, avx=0.0, avy=0.0, phi_foot=math.pi / 2, w_foot=0.0, x0=0.0, coef=PAPER):
    R, contact = bed_reaction(coef, ax, ay, avx, avy, phi_foot, w_foot, x0)
    return R, bool(contact)


def test_paper_file_holds_the_paper_values():
    coef = load_bed(BED_FILE)
    # Appendix A: 6230 dy^2 + 1530 dy, (178 dy^2 + 43.5 dy) dy', 240, 660, (22 dy - 0.2) per degree, 1.2.
    assert (coef.ky2, coef.ky1, coef.cy2, coef.cy1, coef.kx, coef.cx, coef.c_theta) == (
        6230.0, 1530.0, 178.0, 43.5, 240.0, 660.0, 1.2)
    assert coef.ktheta_slope == pytest.approx(22.0 * 180.0 / math.pi, rel=1e-15)
    assert coef.ktheta_offset == pytest.approx(-0.2 * 180.0 / math.pi, rel=1e-15)
    assert coef.surface_y == 0.0


def test_hand_computed_point_in_contact():
    # Ankle 0.1 m below the bed, sinking at 2 m/s, 0.03 m ahead of touchdown moving forward at 0.3 m/s,
    # foot turned 0.2 rad clockwise from horizontal and turning counter-clockwise at 0.5 rad/s.
    R, contact = reaction(ax=0.05, ay=-0.1, avx=0.3, avy=-2.0, phi_foot=math.pi / 2 - 0.2, w_foot=0.5, x0=0.02)
    assert contact
    # dy = 0.1, dy' = 2:  Ry = 6230*0.01 + 1530*0.1 + (178*0.01 + 43.5*0.1)*2 = 62.3 + 153 + 12.26 = 227.56 N
    # dx = 0.03, dx' = 0.3:  Rx = -(240*0.03 + 660*0.3) = -(7.2 + 198) = -205.2 N
    # theta4 = 0.2, theta4' = -0.5, k_theta = (22*0.1 - 0.2) deg^-1 = 2.0 * 57.29577951308232 N m/rad:
    #   MA = 114.59155902616465 * 0.2 + 1.2 * (-0.5) = 22.91831180523293 - 0.6 = 22.31831180523293 N m
    # (tolerance: a few ulps of the terms)
    np.testing.assert_allclose(R, [-205.2, 227.56, 22.31831180523293], rtol=1e-13)


def test_hand_computed_point_shallow_contact():
    # dy = 0.005 < 0.2/22 = 0.00909 m: the rotational stiffness is clamped to 0, only damping remains.
    # Ry = 6230*0.005^2 + 1530*0.005 + (178*0.005^2 + 43.5*0.005)*(-1) = 0.15575 + 7.65 - 0.22195 = 7.5838 N
    # MA = 0 * 0.3 + 1.2 * (-(-1.0)) = 1.2 N m;  Rx = -(240*(-0.01) + 660*0) = 2.4 N
    R, contact = reaction(ax=-0.01, ay=-0.005, avy=1.0, phi_foot=math.pi / 2 - 0.3, w_foot=-1.0)
    assert contact
    np.testing.assert_allclose(R, [2.4, 7.5838, 1.2], rtol=1e-12)


def test_canvas_cannot_pull():
    # Rising fast near the surface: 6230*1e-4 + 1530*0.01 + (178*1e-4 + 43.5*0.01)*(-50)
    #   = 0.623 + 15.3 - 22.64 = -6.717 N before the clamp, so Ry = 0.
    R, contact = reaction(ay=-0.01, avy=50.0)
    assert contact and R[1] == 0.0
    rng = np.random.default_rng(1)
    n = 2000
    R, contact = bed_reaction(PAPER, rng.normal(0, 0.2, n), rng.uniform(-0.8, 0.1, n), rng.normal(0, 2, n),
                              rng.normal(0, 10, n), rng.uniform(-10, 10, n), rng.normal(0, 10, n), 0.0)
    assert np.all(R[:, 1] >= 0.0)
    assert np.any(R[:, 1] == 0.0) and np.any(R[:, 1] > 100.0)    # both regimes were sampled


@pytest.mark.parametrize("ay", [0.0, 1e-12, 0.3, 2.0])
def test_zero_out_of_contact(ay):
    R, contact = reaction(ax=0.4, ay=ay, avx=3.0, avy=-7.0, phi_foot=0.3, w_foot=5.0, x0=-1.0)
    assert not contact
    assert np.array_equal(R, np.zeros(3))
    assert deflection(PAPER, ay) == 0.0


def test_signs_restoring_and_dissipative():
    # Rx restores the touchdown point and opposes the ankle's horizontal velocity.
    assert reaction(ax=0.05)[0][0] < 0 < reaction(ax=-0.05)[0][0]
    assert reaction(avx=0.5)[0][0] < 0 < reaction(avx=-0.5)[0][0]
    # Ry grows with the deflection (restoring, pushes up) and with the sinking speed (dissipative).
    assert 0 < reaction(ay=-0.05)[0][1] < reaction(ay=-0.1)[0][1]
    assert reaction(ay=-0.1, avy=1.0)[0][1] < reaction(ay=-0.1)[0][1] < reaction(ay=-0.1, avy=-1.0)[0][1]
    # MA turns the foot back towards horizontal (phi_foot = pi/2) and opposes its rotation.
    for dphi in (-0.3, 0.3):
        assert reaction(ay=-0.2, phi_foot=math.pi / 2 + dphi)[0][2] * dphi < 0
    for w in (-2.0, 2.0):
        assert reaction(ay=-0.2, w_foot=w)[0][2] * w < 0
    # The damping part of the bed's power on the body is never positive.
    rng = np.random.default_rng(2)
    for _ in range(50):
        avx, avy, w = rng.normal(0, 2, 3)
        R0, _ = reaction(ay=-0.15, phi_foot=1.2)
        R1, _ = reaction(ay=-0.15, phi_foot=1.2, avx=avx, avy=avy, w_foot=w)
        assert (R1 - R0) @ [avx, avy, w] <= 0.0


def test_theta4_wraps_after_one_somersault():
    base = reaction(ay=-0.2, phi_foot=math.pi / 2 - 0.25, w_foot=0.4)[0]
    back = reaction(ay=-0.2, phi_foot=math.pi / 2 - 0.25 + 2 * math.pi, w_foot=0.4)[0]   # back somersault
    front = reaction(ay=-0.2, phi_foot=math.pi / 2 - 0.25 - 2 * math.pi, w_foot=0.4)[0]  # front somersault
    # phi_foot +- 2 pi differs from the base only by the rounding of 2 pi: ~1e-15 rad in theta4.
    np.testing.assert_allclose(back, base, rtol=1e-13)
    np.testing.assert_allclose(front, base, rtol=1e-13)
    # k_theta = (22*0.2 - 0.2)*180/pi; theta4 = 0.25 -> MA = 240.642274 * 0.25 - 1.2 * 0.4 (hand)
    assert base[2] == pytest.approx((22 * 0.2 - 0.2) * DEG * 0.25 - 1.2 * 0.4, rel=1e-13)


def test_wrap_angle_interval():
    np.testing.assert_allclose(wrap_angle([math.pi, -math.pi, 3 * math.pi / 2, -3 * math.pi / 2, 0.1 + 4 * math.pi]),
                               [math.pi, math.pi, -math.pi / 2, math.pi / 2, 0.1], atol=1e-14)


def test_batch_equals_single_calls():
    rng = np.random.default_rng(3)
    n = 50
    args = (rng.normal(0, 0.2, n), rng.uniform(-0.5, 0.1, n), rng.normal(0, 1, n), rng.normal(0, 5, n),
            rng.uniform(-7, 7, n), rng.normal(0, 5, n), rng.normal(0, 0.2, n))
    R, contact = bed_reaction(PAPER, *args)
    assert R.shape == (n, 3) and contact.shape == (n,)
    for i in range(n):
        Ri, ci = bed_reaction(PAPER, *(a[i] for a in args))
        assert np.array_equal(Ri, R[i]) and bool(ci) == contact[i]


def test_surface_level_moves_the_contact():
    coef = BedCoefficients(surface_y=0.5)
    R, contact = reaction(ay=0.4, coef=coef)          # 0.1 m below a bed at 0.5 m
    R0, _ = reaction(ay=-0.1)
    assert contact and np.allclose(R, R0, rtol=1e-12)
    assert deflection(coef, 0.4) == pytest.approx(0.1, rel=1e-12)


def test_contact_memory():
    bed = BedContact(PAPER)
    assert bed.touchdown_x is None
    R, contact = bed.reaction(0.3, 0.05, 0.0, -5.0, math.pi / 2, 0.0)
    assert not contact and R == (0.0, 0.0, 0.0)
    bed.update(0.3, 0.05)
    assert bed.touchdown_x is None
    # First contact at x = 0.10: before `update`, dx = 0, so Rx = -660 * 0.2 = -132 N.
    R, contact = bed.reaction(0.10, -0.01, 0.2, -5.0, math.pi / 2, 0.0)
    assert contact and R[0] == pytest.approx(-132.0, rel=1e-14)
    bed.update(0.10, -0.01)
    assert bed.touchdown_x == 0.10
    # Later in contact at x = 0.15, at rest horizontally: Rx = -240 * 0.05 = -12 N.
    R, _ = bed.reaction(0.15, -0.2, 0.0, 0.0, math.pi / 2, 0.0)
    assert R[0] == pytest.approx(-12.0, rel=1e-12)
    bed.update(0.15, -0.2)
    assert bed.touchdown_x == 0.10                     # kept while in contact
    bed.update(0.4, 0.02)                              # lift-off: forgotten
    assert bed.touchdown_x is None
    bed.update(0.5, -0.001)                            # the next landing has its own touchdown point
    assert bed.touchdown_x == 0.5


@pytest.mark.parametrize("i, name", [(0, "ankle_x"), (1, "ankle_y"), (2, "ankle_vx"), (3, "ankle_vy"),
                                     (4, "phi_foot"), (5, "w_foot"), (6, "touchdown_x")])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_inputs_raise(i, name, bad):
    args = [0.0, -0.1, 0.0, 0.0, 1.5, 0.0, 0.0]
    args[i] = bad
    with pytest.raises(ValueError, match=f"^{name} must be finite"):
        bed_reaction(PAPER, *args)


def test_bad_coefficients(tmp_path):
    with pytest.raises(ValueError, match="bed kx = -1.0 must be >= 0"):
        BedCoefficients(kx=-1.0)
    with pytest.raises(ValueError, match="bed cy1 must be finite"):
        BedCoefficients(cy1=float("nan"))
    bad = tmp_path / "bed.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=f"{bad}: cannot read bed file"):
        load_bed(bad)
    bad.write_text(json.dumps({"coefficients": {"kx": 1.0, "stiffness": 3.0}}))
    with pytest.raises(ValueError, match=f"{bad}: unknown bed coefficient.*stiffness"):
        load_bed(bad)
    bad.write_text(json.dumps({"coefficients": {"cx": -5.0}}))
    with pytest.raises(ValueError, match=f"{bad}: bed cx = -5.0 must be >= 0"):
        load_bed(bad)
