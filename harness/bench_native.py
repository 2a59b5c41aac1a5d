"""Benchmark of the native C FMUs: the 1.6 s somersault co-simulated at 1 ms, native vs pythonfmu.

The same coupled run (bed inputs <- athlete outputs, read the bed, athlete inputs <- bed reaction +
torques, doStep both, on the grid t = n h) with four combinations, measured in one process:
  native   / pythonfmu     build/native/{Athlete,Bed}.fmu or build/{Athlete,Bed}.fmu,
  C API    / fmpy          a lean master that calls the FMUs' fmi2GetReal/SetReal/DoStep through
                           ctypes with preallocated buffers (six calls per step, no per-step Python
                           objects), or the same loop through fmpy.fmi2.FMU2Slave get/set/doStep.
Torques: data/recordings/back_pike/truth_torques.csv linearly interpolated at each step's start,
starting from the recording's first state, when that file exists; otherwise a 1.6 s drop onto the
bed and flight, with the torque table of a PD law around a standing posture recorded from a first
native run (so every run is fed the same feed-forward table). Real-time factor = simulated time /
wall time, the best of several runs (the least disturbed on a shared machine). Target (issue 9):
native >= 200x faster than real time; the ratio to the pythonfmu run is reported.

    .venv/bin/python -m harness.bench_native [--quick]
"""

import argparse
import ctypes
import importlib.util
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from .paths import ATHLETE_FMU, BED_FMU, BED_FILE, BUILD, RECORDINGS, ROOT

TARGET_RTF = 200.0
H = 1e-3          # [s] communication step
DURATION = 1.6    # [s]
CASE = RECORDINGS / "back_pike"
COUPLED = ("ankle_x", "ankle_y", "ankle_vx", "ankle_vy", "phi_foot", "w_foot")
REACTION = ("bed_Rx", "bed_Ry", "bed_MA")
TAUS = ("tau_hip", "tau_knee", "tau_ankle", "tau_shoulder", "tau_elbow", "tau_neck")
COORDS = ("x_hip", "y_hip", "phi_trunk", "phi_thigh", "phi_shank", "phi_foot", "phi_upper_arm",
          "phi_forearm", "phi_head")
RATES = ("vx_hip", "vy_hip", "w_trunk", "w_thigh", "w_shank", "w_foot", "w_upper_arm", "w_forearm", "w_head")
RECORD = COUPLED + COORDS + RATES  # one row per step: the bed's inputs first, then the state
JOINT_SEGMENTS = ((0, 1), (1, 2), (2, 3), (0, 4), (4, 5), (0, 6))  # (proximal, distal), as model.BT


def native_fmus():
    """Paths of the native FMUs, built into build/native by fmu/native/build_native.py if not up to date."""
    spec = importlib.util.spec_from_file_location("build_native", ROOT / "fmu" / "native" / "build_native.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    athlete, bed = module.build(BUILD / "native", quiet=True)
    return athlete, bed


class Slave:
    """A started FMU2Slave (fmpy), parameters set, and the raw C entry points for a lean master."""

    def __init__(self, path, parameters=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(path))
        self.model = md.coSimulation.modelIdentifier
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.unzipdir = extract(str(path))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.unzipdir, modelIdentifier=self.model,
                             instanceName=f"bench_{self.model}")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        if parameters:
            self.fmu.setReal([self.vr[k] for k in parameters], [float(v) for v in parameters.values()])
        self.fmu.exitInitializationMode()
        # Prototypes over fmpy's own function addresses that take plain addresses, so the hot loop
        # passes ints and builds no ctypes objects. (No second dlopen: a library kept loaded past
        # fmpy's dlclose would run pythonfmu's C++ destructors after the interpreter is gone.)
        buffers = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t,
                                   ctypes.c_void_p)
        step = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)

        def address(name):
            return ctypes.cast(getattr(self.fmu.dll, name), ctypes.c_void_p).value

        self.get_real = buffers(address("fmi2GetReal"))
        self.set_real = buffers(address("fmi2SetReal"))
        self.do_step = step(address("fmi2DoStep"))
        self.component = self.fmu.component

    def refs(self, names):
        """A value-reference array for the C API (kept alive by the caller) and its address."""
        arr = np.array([self.vr[n] for n in names], dtype=np.uint32)
        return arr, arr.ctypes.data

    def free(self):
        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()
            import shutil
            shutil.rmtree(self.unzipdir, ignore_errors=True)


def run_c_api(athlete, bed, torques, h=H):
    """The coupled run through the FMUs' C API; (states (n, 24) per RECORD, inputs (n, 9), steps done)."""
    n = len(torques)
    rec = np.zeros((n, len(RECORD)))
    inputs = np.zeros((n, 9))
    inputs[:, :6] = torques
    vr_rec, a_rec = athlete.refs(RECORD)
    vr_bin, a_bin = bed.refs(COUPLED)
    vr_bout, a_bout = bed.refs(REACTION)
    vr_ain, a_ain = athlete.refs(TAUS + REACTION)
    ca, cb = athlete.component, bed.component
    a_get, a_set, a_step = athlete.get_real, athlete.set_real, athlete.do_step
    b_get, b_set, b_step = bed.get_real, bed.set_real, bed.do_step
    rec0, rstride = rec.ctypes.data, rec.strides[0]
    in0, istride = inputs.ctypes.data, inputs.strides[0]
    nrec = len(RECORD)
    done = 0
    for i in range(n):
        t = i * h
        row, inp = rec0 + i * rstride, in0 + i * istride
        s = a_get(ca, a_rec, nrec, row)          # ankle, foot, state: the bed's inputs are row[0:6]
        s |= b_set(cb, a_bin, 6, row)
        s |= b_get(cb, a_bout, 3, inp + 48)     # reaction into the athlete's inputs [6:9]
        s |= a_set(ca, a_ain, 9, inp)
        s |= b_step(cb, t, h, 1)
        s |= a_step(ca, t, h, 1)
        if s:
            break
        done = i + 1
    del vr_rec, vr_bin, vr_bout, vr_ain
    return rec, inputs, done


def run_fmpy(athlete, bed, torques, h=H):
    """The same coupled run through fmpy's FMU2Slave methods; (states (n, 24), steps done)."""
    from fmpy.fmi1 import FMICallException

    n = len(torques)
    rec = np.zeros((n, len(RECORD)))
    vr_rec = [athlete.vr[k] for k in RECORD]
    vr_bin = [bed.vr[k] for k in COUPLED]
    vr_bout = [bed.vr[k] for k in REACTION]
    vr_ain = [athlete.vr[k] for k in TAUS + REACTION]
    fa, fb = athlete.fmu, bed.fmu
    tl = torques.tolist()
    done = 0
    try:
        for i in range(n):
            t = i * h
            row = fa.getReal(vr_rec)
            rec[i] = row
            fb.setReal(vr_bin, row[:6])
            reaction = fb.getReal(vr_bout)
            fa.setReal(vr_ain, tl[i] + reaction)
            fb.doStep(t, h)
            fa.doStep(t, h)
            done = i + 1
    except FMICallException:
        pass
    return rec, done


def pd_table(athlete_path, bed_path, parameters, n, h=H):
    """Torques (n, 6) [N m] of a PD law around the start posture, recorded from a native coupled run."""
    ath, bed = Slave(athlete_path, parameters), Slave(bed_path)
    x0 = np.array([parameters[f"{k}_start"] for k in COORDS + RATES])
    rel0 = np.array([x0[2 + d] - x0[2 + p] for p, d in JOINT_SEGMENTS])
    kp = np.array([3000.0, 3000.0, 800.0, 300.0, 100.0, 200.0])  # [N m/rad]
    kd = np.array([60.0, 60.0, 15.0, 8.0, 3.0, 5.0])              # [N m s/rad]
    vr_x = [ath.vr[k] for k in COORDS + RATES]
    taus = np.zeros((n, 6))
    try:
        for i in range(n):
            t = i * h
            x = np.array(ath.fmu.getReal(vr_x))
            bed.fmu.setReal([bed.vr[k] for k in COUPLED], ath.fmu.getReal([ath.vr[k] for k in COUPLED]))
            reaction = bed.fmu.getReal([bed.vr[k] for k in REACTION])
            rel = np.array([x[2 + d] - x[2 + p] for p, d in JOINT_SEGMENTS])
            wrel = np.array([x[11 + d] - x[11 + p] for p, d in JOINT_SEGMENTS])
            taus[i] = -kp * (rel - rel0) - kd * wrel
            ath.fmu.setReal([ath.vr[k] for k in TAUS + REACTION], list(taus[i]) + reaction)
            bed.fmu.doStep(t, h)
            ath.fmu.doStep(t, h)
    finally:
        ath.free()
        bed.free()
    return taus


def scenario(athlete_path, bed_path, n):
    """(athlete parameters, bed parameters, torques (n, 6), description) of the benchmark run."""
    from somersault_physics import interface
    from somersault_physics.bed import load_bed
    from somersault_physics.body import load_body

    bed_parameters = load_bed(BED_FILE).to_parameters()
    truth = CASE / "truth_torques.csv"
    if truth.exists():
        body = load_body(CASE / "body.json")
        tt = np.genfromtxt(truth, delimiter=",", names=True)
        rec = np.genfromtxt(CASE / "recording.csv", delimiter=",", names=True)
        dt = rec["time"][1] - rec["time"][0]
        g = 9.81
        parameters = body.to_parameters()
        for k in COORDS:
            parameters[f"{k}_start"] = float(rec[k][0])
        # rates from the first two samples: exact for the recording's rigid fall before touchdown
        for k, r in zip(COORDS, RATES):
            parameters[f"{r}_start"] = float((rec[k][1] - rec[k][0]) / dt + (g * dt / 2 if k == "y_hip" else 0.0))
        t = rec["time"][0] + H * np.arange(n)
        torques = np.column_stack([np.interp(t, tt["time"], tt[k]) for k in TAUS])
        note = (f"back pike: {truth.relative_to(ROOT)} interpolated linearly, from the recording's "
                f"first state; torques held after t = {tt['time'][-1]:.3f} s")
        return parameters, bed_parameters, torques, note
    parameters = {f"{k}_start": interface.DEFAULT_START[k] for k in COORDS + RATES}
    torques = pd_table(athlete_path, bed_path, parameters, n)
    note = ("no truth_torques.csv yet: 1.6 s drop onto the bed and flight, feed-forward torques of a "
            "PD law around the standing posture")
    return parameters, bed_parameters, torques, note


def timed(fn, repeats):
    """(best wall time [s], last result) over `repeats` calls of fn()."""
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def measure(kind, paths, parameters, bed_parameters, torques, repeats):
    """{master: (best wall time, states, steps)} for one pair of FMUs and both masters."""
    out = {}
    for master, loop in (("C API", lambda a, b: run_c_api(a, b, torques)),
                         ("fmpy", lambda a, b: run_fmpy(a, b, torques))):
        def once():
            a, b = Slave(paths[0], parameters), Slave(paths[1], bed_parameters)
            try:
                t0 = time.perf_counter()
                res = loop(a, b)
                return time.perf_counter() - t0, res
            finally:
                a.free()
                b.free()
        best, res = math.inf, None
        for _ in range(repeats):
            wall, res = once()
            best = min(best, wall)
        out[master] = (best, res[0], res[-1])
    return out


def run(quick=False):
    """Rows (area, quantity, value, unit, target, met, note) of the native FMU benchmark."""
    n = int(round(DURATION / H))
    native = native_fmus()
    parameters, bed_parameters, torques, scenario_note = scenario(*native, n)
    rows = []
    reps_native, reps_py = (2, 1) if quick else (7, 2)
    results = {"native": measure("native", native, parameters, bed_parameters, torques, reps_native)}
    have_py = ATHLETE_FMU.exists() and BED_FMU.exists()
    if have_py:
        results["pythonfmu"] = measure("pythonfmu", (ATHLETE_FMU, BED_FMU), parameters, bed_parameters,
                                       torques, reps_py)
    for kind, by_master in results.items():
        for master, (wall, states, steps) in by_master.items():
            sim = steps * H
            rtf = sim / wall
            target = f">= {TARGET_RTF:g}" if kind == "native" and master == "C API" else ""
            met = bool(rtf >= TARGET_RTF) if target else None
            partial = "" if steps == n else f"; stopped at t = {sim:.3f} s (discarded step)"
            rows.append(dict(area="native", quantity=f"real-time factor, {kind} FMUs, {master} master",
                             value=round(rtf, 1), unit="x real time", target=target, met=met,
                             note=f"{sim:.3f} s at {H * 1e3:g} ms in {wall * 1e3:.1f} ms (best of "
                                  f"{reps_native if kind == 'native' else reps_py}){partial}"))
    if have_py:
        for master in ("C API", "fmpy"):
            ratio = results["pythonfmu"][master][0] / results["native"][master][0]
            rows.append(dict(area="native", quantity=f"speed-up native / pythonfmu, {master} master",
                             value=round(ratio, 1), unit="x", target="", met=None,
                             note="wall time of the pythonfmu run / the native run, same loop"))
        a, b = results["native"]["C API"][1], results["pythonfmu"]["C API"][1]
        steps = min(results["native"]["C API"][2], results["pythonfmu"]["C API"][2])
        diff = float(np.max(np.abs(a[:steps, 6:15] - b[:steps, 6:15]))) if steps else math.nan
        rows.append(dict(area="native", quantity="max |native - pythonfmu| over the run, q", value=diff,
                         unit="m, rad", target="<= 1e-9", met=bool(diff <= 1e-9),
                         note=f"{steps} steps; " + scenario_note))
    else:
        rows.append(dict(area="native", quantity="speed-up native / pythonfmu", value="n/a", unit="",
                         target="", met=None, note=f"{ATHLETE_FMU} or {BED_FMU} not built: run ./build.sh"))
    rows.append(dict(area="native", quantity="Athlete doStep through the C API (1 ms, 1 RK4 sub-step)",
                     value=round(_do_step_us(native[0], parameters), 2), unit="us", target="", met=None,
                     note="one ctypes call per step, free flight; physics plus FMI layer"))
    return rows


def _do_step_us(path, parameters, n=20000):
    """Mean cost of one Athlete doStep [us] through the raw C entry point (best of 3)."""
    params = dict(parameters, max_speed=1e9)  # a long free fall must not be discarded
    ath = Slave(path, params)
    try:
        step, c = ath.do_step, ath.component
        best = math.inf
        k = 0
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(n):
                step(c, k * H, H, 1)
                k += 1
            best = min(best, (time.perf_counter() - t0) / n * 1e6)
    finally:
        ath.free()
    return best


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args(argv)
    for row in run(args.quick):
        print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
