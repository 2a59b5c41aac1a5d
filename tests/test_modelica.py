"""The Modelica package modelica/Trampoline, compiled and simulated by rumoca, against the Python
physics (somersault_physics) and the FMU co-simulation (build/Athlete.fmu + build/Bed.fmu).

The Python references are independent of the Modelica source: solve_ivp (DOP853) over
model.accelerations and bed.bed_reaction, split into flight and contact phases at the instant the
ankle crosses the bed's rest level, where the touchdown point is taken.
"""

import json
import math
import re

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from harness import modelica_run as mr
from harness.paths import ATHLETE_FMU, BED_FILE, BED_FMU, DEFAULT_BODY
from somersault_physics import bed as sb
from somersault_physics import interface
from somersault_physics import model as pm
from somersault_physics.body import load_body

PI = math.pi
# The examples' initial states and posture springs, as written in modelica/Trampoline/Examples/*.mo.
FLIGHT_Q0 = np.array([0.0, 2.5, 3.0, 0.3, 0.1, 1.4, 2.8, 2.6, 3.2])
FLIGHT_V0 = np.array([0.4, 4.0, 3.0, 4.5, 2.0, -1.0, 6.0, 5.0, 2.5])
DROP_Q0 = np.array([0.0, 0.95, PI, 0.0, 0.0, PI / 2, PI, PI, PI])  # Athlete defaults = interface.DEFAULT_START
DROP_V0 = np.array([0.0, -6.0, 0, 0, 0, 0, 0, 0, 0])
DROP_K = np.array([1500.0, 1500.0, 200.0, 300.0, 100.0, 200.0])
DROP_C = np.array([60.0, 60.0, 3.0, 10.0, 3.0, 5.0])
SOMERSAULT_Q0 = np.array([0.0, 0.89, PI, 0.0, 0.0, PI / 2, PI, PI, PI])
SOMERSAULT_V0 = np.array([0.0, 7.0, 3.7, 3.7, 3.7, 3.7, 3.7, 3.7, 3.7])
SOMERSAULT_K = np.array([300.0, 1500.0, 200.0, 300.0, 100.0, 200.0])
SOMERSAULT_C = np.array([20.0, 60.0, 3.0, 10.0, 3.0, 5.0])
SOMERSAULT_TABLE = np.array([[0.00, 0, 0, 0, 0, 0, 0], [0.15, 0, 0, 0, 0, 0, 0], [0.35, 450, 0, 0, 0, 0, 0],
                             [0.85, 450, 0, 0, 0, 0, 0], [1.05, 0, 0, 0, 0, 0, 0], [2.00, 0, 0, 0, 0, 0, 0]])
B = pm.BT[2:, :].T  # (6, 7): joint angle = phi_distal - phi_proximal
ANGLES = pm.COORDINATES[2:]


@pytest.fixture(scope="module")
def params():
    return pm.params_from_body(load_body(DEFAULT_BODY))


@pytest.fixture(scope="module")
def coef():
    return sb.load_bed(BED_FILE)


@pytest.fixture(scope="module")
def flight():
    return mr.on_grid(mr.simulate("Trampoline.Examples.Flight", stop_time=1.0, interval=0.01, tolerance=1e-10), 0.01)


@pytest.fixture(scope="module")
def drop():
    return mr.on_grid(mr.simulate("Trampoline.Examples.Drop", stop_time=1.0, interval=0.005, tolerance=1e-8), 0.005)


def python_reference(p, coef, q0, v0, t_eval, torque, rtol=1e-10, atol=1e-10):
    """Athlete + bed with the Python physics: states (len(t_eval), 18) at t_eval [s].

    torque(t, q, qd) -> (6,) [N m]. Integrated phase by phase: a terminal event where the ankle
    crosses surface_y switches between flight (no reaction) and contact (bed_reaction with the
    touchdown x taken at the crossing).
    """
    t, t_end, y = 0.0, float(t_eval[-1]), np.concatenate([q0, v0])
    ankle = pm.point_position(p, q0, "ankle")
    contact, x_td = bool(ankle[1] < coef.surface_y), float(ankle[0])

    def rhs(t, y, contact, x_td):
        q, qd = y[:9], y[9:]
        reaction = np.zeros(3)
        if contact:
            a, va = pm.point_position(p, q, "ankle"), pm.point_velocity(p, q, qd, "ankle")
            reaction = sb.bed_reaction(coef, a[0], a[1], va[0], va[1], q[5], qd[5], x_td)[0]
        return np.concatenate([qd, pm.accelerations(p, q, qd, torque(t, q, qd), reaction)])

    def crossing(t, y, contact, x_td):
        return pm.point_position(p, y[:9], "ankle")[1] - coef.surface_y

    crossing.terminal = True
    out = np.full((len(t_eval), 18), np.nan)
    while True:
        crossing.direction = 1.0 if contact else -1.0
        sel = t_eval >= t
        sol = solve_ivp(rhs, (t, t_end), y, method="DOP853", t_eval=t_eval[sel], events=crossing,
                        args=(contact, x_td), rtol=rtol, atol=atol)
        assert sol.status >= 0, sol.message
        out[np.flatnonzero(sel)[:sol.y.shape[1]]] = sol.y.T
        if sol.status != 1:
            return out
        t, y = float(sol.t_events[0][0]), sol.y_events[0][0]
        contact = not contact
        if contact:
            x_td = float(pm.point_position(p, y[:9], "ankle")[0])


def posture_torque(q0, k, c, table=None):
    """Joint spring-dampers about the posture q0 (plus an optional torque table), as in Drop/Somersault."""
    theta0 = B @ q0[2:]

    def torque(t, q, qd):
        tau = -k * (B @ q[2:] - theta0) - c * (B @ qd[2:])
        if table is not None:
            tau = tau + np.array([np.interp(t, table[:, 0], table[:, j]) for j in range(1, 7)])
        return tau
    return torque


# --- the compiler's structural check ---------------------------------------------------------------

@pytest.mark.parametrize("name", mr.MODELS + mr.EXAMPLES)
def test_model_compiles_balanced(name):
    info = mr.structure(name)
    assert info["is_balanced"] and info["is_matched"], info
    assert info["n_equations"] == info["n_unknowns"]
    if "Athlete" in name or name.endswith(("Flight", "Drop", "Somersault")):
        assert info["n_states"] == 18  # q and q' of the 9 coordinates


def test_package_order_lists_every_class():
    for folder in (mr.MODELICA / "Trampoline", mr.MODELICA / "Trampoline" / "Examples"):
        order = (folder / "package.order").read_text().split()
        files = sorted(f.stem for f in folder.glob("*.mo") if f.stem != "package")
        assert sorted(n for n in order if (folder / f"{n}.mo").exists() or (folder / n).is_dir()) == sorted(
            files + [d.name for d in folder.iterdir() if d.is_dir()])


# --- interface, units, descriptions, record values ---------------------------------------------------

def _interface(table, causality):
    return {name: unit for name, c, unit, _, _ in table if c == causality}


@pytest.mark.parametrize("name, table", [("Trampoline.Athlete", interface.ATHLETE), ("Trampoline.Bed", interface.BED)])
def test_inputs_outputs_and_units_match_the_fmu(name, table):
    variables = mr.variables(name)
    for kind in ("input", "output"):
        want = _interface(table, kind)
        got = {v["name"]: v["unit"] for v in variables if v["causality"] == kind}
        assert set(got) == set(want), f"{name} {kind}s differ from the FMU"
        for var, unit in want.items():
            assert (got[var] or "") == unit, f"{name}.{var}: unit {got[var]!r}, FMU {unit!r}"


def test_athlete_parameters_match_the_fmu(drop):
    m = mr.load("Trampoline.Athlete")
    names = set(m.parameters.names)
    for name, causality, unit, _, start in interface.ATHLETE:
        if causality != "parameter" or name in ("rk4_substep", "max_speed", "max_rate"):
            continue  # solver settings of the FMU; rumoca chooses its own steps
        key = name if name == "g" or name.endswith("_start") else f"body.{name}"
        assert key in names, key
        assert m.parameters[key].unit == unit, key
        value = m.parameters[key].value
        if value is None:  # bound to an expression (pi / 2): read the initial state of Drop, which keeps the defaults
            value = drop[f"athlete.{name[:-len('_start')]}"][0]
        assert value == pytest.approx(start, rel=1e-12, abs=1e-15), key


def test_records_hold_the_data_files():
    body = json.loads(DEFAULT_BODY.read_text())["segments"]
    m = mr.load("Trampoline.Athlete")
    for seg, fields in body.items():
        for field, value in fields.items():
            key = f"body.{seg}_{field}"
            if key in m.parameters.names:
                assert m.parameters[key].value == value, key
    bed = json.loads(BED_FILE.read_text())["coefficients"]
    mb = mr.load("Trampoline.Bed")
    for key, value in bed.items():
        assert mb.parameters[f"coef.{key}"].value == pytest.approx(value, rel=1e-15), key


# A declaration: optional prefixes, a type, then anything (matrix literals may hold ";") up to ";".
_DECL = re.compile(r"^\s*(?:(?:final|parameter|constant|discrete|input|output)\s+)*"
                   r"(?:Real|Integer|Boolean|Units\.\w+|Trampoline\.\w+|BodyParameters|BedCoefficients)\b"
                   r"(?:\[[^\]]*\]|\([^;]*?\)(?=[^()]*\")|[^;\[])*;", re.M)


def test_every_declaration_has_a_description():
    files = sorted((mr.MODELICA / "Trampoline").rglob("*.mo"))
    assert len(files) >= 10
    missing = []
    for f in files:
        text = f.read_text()
        for decl in _DECL.findall(text):
            if not re.search(r'"[^"]+"\s*;\s*$', decl.strip()):
                missing.append(f"{f.name}: {decl.strip()[:80]}")
        for kind in ("model", "block", "record", "package", "function", "type"):
            for head in re.findall(rf"^\s*{kind}\s+\w+\s*(.*)$", text, re.M):
                if not head.startswith('"') and not head.startswith("="):
                    missing.append(f"{f.name}: {kind} {head[:60]}")
    assert not missing, "\n".join(missing)
    # and the compiler sees them: every variable and parameter of the coupled example
    undocumented = [v["name"] for v in mr.variables("Trampoline.Examples.Somersault") if not v["description"]]
    assert not undocumented, undocumented


# --- simulations against the Python physics --------------------------------------------------------

def test_flight_matches_python(flight, params):
    t = flight["time"]
    ref = python_reference(params, sb.BedCoefficients(), FLIGHT_Q0, FLIGHT_V0, t, lambda *a: np.zeros(6),
                           rtol=1e-12, atol=1e-12)
    q = mr.columns(flight, pm.COORDINATES, "athlete.")
    # The target: every angle within 1e-5 rad after 1 s (measured: ~1e-10 with rtol 1e-10).
    assert t[-1] == pytest.approx(1.0)
    assert flight["athlete.ankle_y"].min() > 0.5  # a real flight: the bed is never reached
    assert np.abs(q[-1, 2:] - ref[-1, 2:9]).max() < 1e-5
    assert np.abs(q - ref[:, :9]).max() < 1e-5
    # The flight is torque free: momentum about the centre of mass and energy are constant (to the
    # solver tolerance times the ~30 kg m^2/s and ~3000 J scales), and equal the Python values.
    qd = mr.columns(flight, pm.RATES, "athlete.")
    H = flight["athlete.angular_momentum"]
    assert np.ptp(H) < 1e-6 * abs(H[0])
    assert H[0] == pytest.approx(float(pm.angular_momentum(params, FLIGHT_Q0, FLIGHT_V0)), rel=1e-12)
    np.testing.assert_allclose(flight["athlete.energy"], pm.energy(params, q, qd), rtol=1e-12)
    for point in ("ankle", "com"):
        xy = pm.point_position(params, q, point)
        np.testing.assert_allclose(flight[f"athlete.{point}_x"], xy[:, 0], atol=1e-12)
        np.testing.assert_allclose(flight[f"athlete.{point}_y"], xy[:, 1], atol=1e-12)
    v = pm.point_velocity(params, q, qd, "ankle")
    np.testing.assert_allclose(flight["athlete.ankle_vx"], v[:, 0], atol=1e-12)
    np.testing.assert_allclose(flight["athlete.ankle_vy"], v[:, 1], atol=1e-12)


def test_flight_of_another_body_matches_python():
    # The body record's values reach the derived arrays (mu, K) when overridden at simulation time.
    path = DEFAULT_BODY.parent / "male_90kg_190cm.json"
    body = json.loads(path.read_text())["segments"]
    params = {f"athlete.body.{seg}_{k}": v for seg, fields in body.items() for k, v in fields.items()
              if not (k == "length" and seg in ("foot", "forearm", "head"))}  # drawing lengths only
    d = mr.on_grid(mr.simulate("Trampoline.Examples.Flight", params=params, tolerance=1e-10), 0.01)
    p = pm.params_from_body(load_body(path))
    ref = python_reference(p, sb.BedCoefficients(), FLIGHT_Q0, FLIGHT_V0, d["time"], lambda *a: np.zeros(6),
                           rtol=1e-12, atol=1e-12)
    assert d["athlete.energy"][0] == pytest.approx(float(pm.energy(p, FLIGHT_Q0, FLIGHT_V0)), rel=1e-12)
    assert np.abs(mr.columns(d, pm.COORDINATES, "athlete.") - ref[:, :9]).max() < 1e-5  # as for the default body


def test_bed_cycle_matches_bed_reaction(coef):
    d = mr.simulate("Trampoline.Examples.BedCycle")
    t = d["time"]
    t_touch = math.asin(0.1 / 0.4) / PI  # the prescribed ankle path of BedCycle reaches y = 0 here
    R, contact = sb.bed_reaction(coef, -0.1 + 0.5 * t, 0.1 - 0.4 * np.sin(PI * t), 0.5,
                                 -0.4 * PI * np.cos(PI * t), PI / 2 + 0.2 * np.sin(6 * t), 1.2 * np.cos(6 * t),
                                 -0.1 + 0.5 * t_touch)
    # Rows at the touchdown and lift-off events come twice (before, after); compare away from them,
    # where both sides evaluate the same closed-form law: equal to rounding (1e-9 of ~1000 N).
    away = np.abs(t - t_touch) > 1e-6
    away &= np.abs(t - (1 - t_touch)) > 1e-6
    assert contact.any() and (~contact).any()
    np.testing.assert_array_equal(d["bed.in_contact"][away] > 0.5, contact[away])
    for i, name in enumerate(("bed_Rx", "bed_Ry", "bed_MA")):
        np.testing.assert_allclose(d[f"bed.{name}"][away], R[away, i], atol=1e-9 * 1000)
    # The when-clause holds the ankle x of the touchdown instant for the whole contact.
    assert d["bed.touchdown_x"][t > t_touch + 1e-6] == pytest.approx(-0.1 + 0.5 * t_touch, abs=1e-9)
    np.testing.assert_allclose(d["bed.deflection"][away], sb.deflection(coef, d["bed.ankle_y"][away]), atol=1e-12)


def test_drop_matches_python(drop, params, coef):
    t = drop["time"]
    ref = python_reference(params, coef, DROP_Q0, DROP_V0, t, posture_torque(DROP_Q0, DROP_K, DROP_C))
    y_hip = drop["athlete.y_hip"]
    # The drop really lands and leaves the bed again: contact, then flight before 1 s.
    contact = drop["bed.in_contact"] > 0.5
    assert contact.any() and not contact[-1] and y_hip.min() < 0.3
    # The target: hip height within 1 mm over 1 s (measured: ~4e-8 m).
    assert np.abs(y_hip - ref[:, 1]).max() < 1e-3
    # and every angle within 1e-6 rad (measured ~2e-9 rad at tolerance 1e-8; the margin covers the
    # bed's kinks at touchdown and lift-off, which both integrators resolve only to their tolerance).
    assert np.abs(mr.columns(drop, ANGLES, "athlete.") - ref[:, 2:9]).max() < 1e-6


def test_somersault_matches_python(params, coef):
    d = mr.on_grid(mr.simulate("Trampoline.Examples.Somersault"), 0.005)
    t = d["time"]
    ref = python_reference(params, coef, SOMERSAULT_Q0, SOMERSAULT_V0, t,
                           posture_torque(SOMERSAULT_Q0, SOMERSAULT_K, SOMERSAULT_C, SOMERSAULT_TABLE))
    # It is a back somersault that lands: the trunk turns by more than 1.8 pi before touchdown.
    contact = d["bed.in_contact"] > 0.5
    first_touch = np.argmax(contact)
    assert first_touch > 0 and d["athlete.phi_trunk"][first_touch] - PI > 1.8 * PI
    np.testing.assert_allclose(d["torques.tau_hip"], np.interp(t, SOMERSAULT_TABLE[:, 0], SOMERSAULT_TABLE[:, 1]),
                               atol=1e-9)
    # Same motion as the Python physics over 1.7 s, through the landing: hip within 1e-5 m and
    # angles within 1e-5 rad (measured ~8e-8 m and ~2e-7 rad at tolerance 1e-8; the landing at
    # 6.9 m/s with 0.8 m of deflection amplifies the tolerance-level differences of the two solvers).
    assert np.abs(d["athlete.y_hip"] - ref[:, 1]).max() < 1e-5
    assert np.abs(mr.columns(d, ANGLES, "athlete.") - ref[:, 2:9]).max() < 1e-5


# --- against the FMU co-simulation ------------------------------------------------------------------

def _fmus_or_skip():
    missing = [str(p) for p in (ATHLETE_FMU, BED_FMU) if not p.is_file()]
    if missing:
        pytest.skip(f"FMU comparison needs {', '.join(missing)} (build them with ./build.sh)")
    from harness import master
    return master


def test_flight_matches_fmu(flight):
    master = _fmus_or_skip()
    system = master.System.from_files(load_body(DEFAULT_BODY), sb.BedCoefficients(),
                                      np.concatenate([FLIGHT_Q0, FLIGHT_V0]))
    res = master.run(system, 0.0, 1.0, coupling=master.Coupling(step=1e-2))
    assert not res.partial, res.failure
    fmu = np.stack([np.interp(flight["time"], res.data["time"], res.data[n]) for n in pm.COORDINATES], -1)
    # Same target as against Python: angles within 1e-5 rad after 1 s (the FMU's RK4 at 1 ms).
    q = mr.columns(flight, pm.COORDINATES, "athlete.")
    assert np.abs(q[-1] - fmu[-1]).max() < 1e-5
    assert np.abs(q - fmu).max() < 1e-5


def test_drop_matches_fmu(drop, coef):
    master = _fmus_or_skip()
    system = master.System.from_files(load_body(DEFAULT_BODY), coef, np.concatenate([DROP_Q0, DROP_V0]))
    feedback = master.Feedback(DROP_K, DROP_C, lambda t: (DROP_Q0, np.zeros(9)))
    res = master.run(system, 0.0, 1.0, feedback=feedback, coupling=master.Coupling(step=1e-3))
    assert not res.partial, res.failure
    y_fmu = np.interp(drop["time"], res.data["time"], res.data["y_hip"])
    # Co-simulation with 1 ms communication steps against the monolithic Modelica model: the
    # issue's 1 mm over 1 s (measured ~3e-5 m, the coupling error of the held bed reaction).
    assert np.abs(drop["athlete.y_hip"] - y_fmu).max() < 1e-3


def test_somersault_matches_fmu(coef):
    master = _fmus_or_skip()
    d = mr.on_grid(mr.simulate("Trampoline.Examples.Somersault"), 0.005)
    system = master.System.from_files(load_body(DEFAULT_BODY), coef,
                                      np.concatenate([SOMERSAULT_Q0, SOMERSAULT_V0]))
    feedback = master.Feedback(SOMERSAULT_K, SOMERSAULT_C, lambda t: (SOMERSAULT_Q0, np.zeros(9)))

    def table(t):
        return np.array([np.interp(t, SOMERSAULT_TABLE[:, 0], SOMERSAULT_TABLE[:, j]) for j in range(1, 7)])

    res = master.run(system, 0.0, 1.7, torque=table, feedback=feedback, coupling=master.Coupling(step=1e-3))
    assert not res.partial, res.failure
    fmu = np.stack([np.interp(d["time"], res.data["time"], res.data[n]) for n in pm.COORDINATES], -1)
    q = mr.columns(d, pm.COORDINATES, "athlete.")
    # 1 ms co-simulation (torques and posture feedback held over each step) against the monolithic
    # model, through the landing: hip within 1 mm, angles within 1e-3 rad (measured ~4e-5 m and
    # ~3e-4 rad, most of it from the landing; ~6e-5 rad in flight).
    assert np.abs(q[:, 1] - fmu[:, 1]).max() < 1e-3
    assert np.abs(q[:, 2:] - fmu[:, 2:]).max() < 1e-3


# --- the helper's command line and errors ---------------------------------------------------------

def test_command_line(tmp_path, capsys):
    assert mr.main(["Trampoline.Bed", "--check"]) == 0
    assert "balanced = True" in capsys.readouterr().out
    out = tmp_path / "cycle.csv"
    assert mr.main(["Trampoline.Examples.BedCycle", "--stop", "0.5", "--out", str(out)]) == 0
    header = out.read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "bed.bed_Ry" in header
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    assert rows[-1, 0] == pytest.approx(0.5) and rows.shape[1] == len(header)
    assert mr.main(["Trampoline.NoSuchModel"]) == 2
    assert "no file" in capsys.readouterr().err


@pytest.mark.parametrize("kwargs, words", [({"stop_time": -1.0}, "stop_time"), ({"interval": 0.0}, "interval")])
def test_simulate_rejects_bad_settings(kwargs, words):
    with pytest.raises(ValueError, match=words):
        mr.simulate("Trampoline.Examples.BedCycle", **kwargs)
