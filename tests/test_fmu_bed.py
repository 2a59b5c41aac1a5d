"""Bed.fmu through fmpy: outputs against the bed law of DESIGN.md, feedthrough, touchdown, state, faults."""

import math

import numpy as np
import pytest

from test_fmu_build import Instance, model_description

INPUTS = ("ankle_x", "ankle_y", "ankle_vx", "ankle_vy", "phi_foot", "w_foot")
OUTPUTS = ("bed_Rx", "bed_Ry", "bed_MA", "in_contact", "deflection")
DEG = 180.0 / math.pi


def bed_law(ax, ay, avx, avy, phi, w, x0):
    """DESIGN.md's bed (paper Appendix A, default coefficients), written out again for the test."""
    if not ay < 0.0:
        return 0.0, 0.0, 0.0, False, 0.0
    dy, dyd = -ay, -avy
    ry = max(0.0, 6230 * dy**2 + 1530 * dy + (178 * dy**2 + 43.5 * dy) * dyd)
    rx = -(240 * (ax - x0) + 660 * avx)
    theta = math.remainder(math.pi / 2 - phi, 2 * math.pi)  # wrapped to [-pi, pi]
    if theta == -math.pi:
        theta = math.pi
    ma = max(0.0, 22 * dy - 0.2) * DEG * theta + 1.2 * (-w)
    return rx, ry, ma, True, dy


def samples(n, seed):
    rng = np.random.default_rng(seed)
    return [dict(ankle_x=rng.uniform(-0.5, 0.5), ankle_y=rng.uniform(-0.35, 0.2), ankle_vx=rng.uniform(-2, 2),
                 ankle_vy=rng.uniform(-8, 8), phi_foot=rng.uniform(-2, 9), w_foot=rng.uniform(-20, 20))
            for _ in range(n)]


def close(got, want):
    # The FMU and the test evaluate the same polynomial in a different order: agreement to
    # 1e-9 relative (plus 1e-9 N absolute near zero) is rounding, a wrong term would be >> that.
    return all(g == w if isinstance(w, bool) else abs(g - w) <= 1e-9 * (1 + abs(w)) for g, w in zip(got, want))


def test_outputs_equal_bed_law_before_touchdown_is_stored():
    bed = Instance("Bed")
    pts = samples(60, seed=11)
    assert 15 < sum(p["ankle_y"] < 0 for p in pts) < 55  # both in and out of contact are sampled
    for p in pts:
        bed.set(**p)  # no doStep: direct feedthrough, first contact instant (dx = 0)
        got = bed.get(*OUTPUTS)
        assert close(got, bed_law(*p.values(), x0=p["ankle_x"])), (p, got)
    bed.free()


def test_touchdown_point_is_held_from_first_contact_until_lift_off():
    bed = Instance("Bed")
    h, t = 1e-3, 0.0
    pts = samples(80, seed=12)
    x0 = None
    for p in pts:
        bed.set(**p)
        got = bed.get(*OUTPUTS)
        want = bed_law(*p.values(), x0=p["ankle_x"] if x0 is None else x0)
        assert close(got, want), (p, x0, got, want)
        assert bed.step(t, h) == 0
        t += h
        x0 = (p["ankle_x"] if x0 is None else x0) if p["ankle_y"] < 0 else None  # DESIGN.md
    bed.free()


def test_feedthrough_dependencies_are_the_declared_ones():
    declared = {u.variable.name: {d.name for d in u.dependencies} for u in model_description("Bed").outputs}
    base = dict(ankle_x=0.1, ankle_y=-0.12, ankle_vx=0.4, ankle_vy=-2.0, phi_foot=1.2, w_foot=3.0)
    bed = Instance("Bed")
    bed.set(**base)
    y0 = bed.get(*OUTPUTS)
    bed.step(0.0, 1e-3)  # store the touchdown point: dx now moves with ankle_x
    found = {o: set() for o in OUTPUTS}
    for name in INPUTS:
        bed.set(**{**base, name: base[name] + 1e-3})
        y = bed.get(*OUTPUTS)
        for o, a, b in zip(OUTPUTS, y0, y):
            if a != b:
                found[o].add(name)
    # ankle_y's part in bed_Rx is the contact switch: cross the rest level to see it.
    bed.set(**{**base, "ankle_y": 0.05})
    for o, a, b in zip(OUTPUTS, y0, bed.get(*OUTPUTS)):
        if a != b:
            found[o].add("ankle_y")
    assert found == declared
    bed.free()


def test_fmu_state_restores_touchdown_point():
    bed = Instance("Bed")
    contact = dict(ankle_x=0.2, ankle_y=-0.05, ankle_vx=0.0, ankle_vy=0.0, phi_foot=math.pi / 2, w_foot=0.0)
    bed.set(**contact)
    assert bed.step(0.0, 1e-3) == 0  # touchdown at x = 0.2
    state = bed.fmu.getFMUstate()
    bed.set(**{**contact, "ankle_y": 0.1})
    assert bed.step(1e-3, 1e-3) == 0  # lift-off: touchdown forgotten
    bed.set(**{**contact, "ankle_x": 0.3})
    assert bed.get("bed_Rx")[0] == 0.0  # new first contact at 0.3: dx = 0
    bed.fmu.setFMUstate(state)
    bed.set(**{**contact, "ankle_x": 0.3})
    assert bed.get("bed_Rx")[0] == pytest.approx(-240 * 0.1, rel=1e-12)  # dx from the restored 0.2
    assert bed.step(1e-3, 1e-3) == 0  # the time was restored with it
    bed.fmu.freeFMUstate(state)
    bed.free()


@pytest.mark.parametrize("name, value", [("ankle_y", math.nan), ("w_foot", math.inf)])
def test_non_finite_input(name, value):
    bed = Instance("Bed")
    bed.set(ankle_y=-0.1)
    bed.set(**{name: value})
    got = bed.get("bed_Rx", "bed_Ry", "bed_MA", "deflection")
    assert all(math.isnan(v) for v in got)  # never a made-up force
    assert any(s == 3 and name in m and str(value) in m and "t = 0.0 s" in m for s, m in bed.messages)
    status = bed.step(0.0, 1e-3)
    assert status == 2
    assert name in bed.messages[-1][1] and str(value) in bed.messages[-1][1]
    bed.set(**{name: -0.1 if name == "ankle_y" else 0.0})
    assert bed.step(0.0, 1e-3) == 0 and bed.get("bed_Ry")[0] > 0
    bed.free()


@pytest.mark.parametrize("params, words", [({"kx": -1.0}, ["kx = -1.0", ">= 0"]),
                                           ({"cy1": math.nan}, ["cy1", "finite"])])
def test_impossible_parameter(params, words):
    bed = Instance("Bed", parameters=params)
    assert bed.step(0.0, 1e-3) == 2
    msg = bed.messages[-1][1]
    assert all(w in msg for w in words) and "t = 0.0 s" in msg, msg
    bed.free()


def test_bad_steps():
    bed = Instance("Bed")
    assert bed.step(0.0, 0.0) == 2
    assert "communicationStepSize = 0.0 s at t = 0.0 s must be > 0" in bed.messages[-1][1]
    assert bed.step(0.0, 1e-3) == 0
    assert bed.step(0.5, 1e-3) == 2
    assert "expected currentCommunicationPoint = 0.001 s but was 0.5 s" in bed.messages[-1][1]
    bed.free()
