"""`somersault replicate`: the main job, recording -> torques -> co-simulation -> replication report.

    somersault replicate RECORDING --body BODY --out DIR [--bed BED] [--step 0.001]
        [--contact-step S] [--scheme midpoint|zoh] [--iterative] [--grid-hz 1000]
        [--closed-loop auto|off|OMEGA] [--noise auto|SIGMA_M,SIGMA_RAD] [--no-figures] [--force]

Steps: Reinsch splines of the recording (harness.smoothing), inverse dynamics on a grid of
--grid-hz (harness.inverse), cubic-spline torque mapping, co-simulation of Athlete.fmu and Bed.fmu
(harness.master): open loop, each phase from the smoothed state at its start, and closed loop over
the whole jump with joint stiffness and damping (natural frequency OMEGA [rad/s]; "auto" first
finds the smallest one that holds the support phase and uses 3.5 times it). Writes into DIR (built in
a temporary folder beside it, then renamed): replication.json, simulated_open_loop.csv,
simulated_closed_loop.csv (the recording's columns at its sample times inside the jump) and the
pictures. Exit 1 if a gating check fails: the open-loop flight (5 mm, 1 deg) or the closed-loop
jump (2 cm, 5 deg, feedback RMS <= 10 % of the inverse-dynamics RMS). The open-loop support phase
is reported but does not gate (a loaded nearly straight knee is unstable without feedback).
"""

import json
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from somersault_physics.bed import load_bed
from somersault_physics.body import load_body
from somersault_physics.model import COORDINATES, params_from_body

from . import master, replication
from .cli import InputError
from .paths import BED_FILE, FMU_KIND_VARIABLE, FMU_KINDS, fmu_pair

FEEDBACK_RMS_LIMIT = 0.10  # feedback torques' RMS / inverse-dynamics torques' RMS (the issue)
# closed loop "auto": the smallest natural frequency that holds the support phase times this margin
# (at the bare minimum the loop is barely stable and amplifies every small error; at 3.5x the
# bench's coupling error of the whole jump is within 1 mm and 0.05 deg)
GAIN_MARGIN = 3.5
FALLBACK_OMEGA = 100.0     # [rad/s] used when no natural frequency up to the search's limit holds


def configure(parser):
    parser.add_argument("recording", type=Path, help="recording.csv (DESIGN.md columns, meta.json beside it)")
    parser.add_argument("--body", type=Path, required=True, help="body file (JSON)")
    parser.add_argument("--bed", type=Path, default=BED_FILE, help=f"bed coefficients (default {BED_FILE.name})")
    parser.add_argument("--out", type=Path, required=True, help="output folder (must not exist, or --force)")
    parser.add_argument("--force", action="store_true", help="replace an existing output folder")
    parser.add_argument("--step", type=float, default=1e-3, help="communication step [s] (default 0.001)")
    parser.add_argument("--contact-step", type=float, default=None, help="smaller step near and in contact [s]")
    parser.add_argument("--scheme", choices=master.SCHEMES, default="midpoint", help="coupling (harness/master.py)")
    parser.add_argument("--iterative", action="store_true", help="repeat each coupled step with rollback until the coupled values agree")
    parser.add_argument("--grid-hz", type=float, default=1000.0,
                        help="inverse-dynamics grid before the torque spline [Hz] (default 1000)")
    parser.add_argument("--closed-loop", default="auto",
                        help="auto (smallest holding natural frequency x 3.5), off, or OMEGA [rad/s]")
    parser.add_argument("--noise", default="auto",
                        help="smoothing: auto (GCV) or 'SIGMA_POS,SIGMA_ANGLE' [m, rad]")
    parser.add_argument("--no-figures", action="store_true", help="skip the pictures and the GIF")
    parser.add_argument("--fmus", choices=FMU_KINDS, default=None,
                        help=f"which FMUs to co-simulate: pythonfmu (build/*.fmu) or native (build/native/*.fmu); "
                             f"default ${FMU_KIND_VARIABLE} or pythonfmu")
    parser.add_argument("--athlete-fmu", type=Path, default=None, help=argparse_hidden())
    parser.add_argument("--bed-fmu", type=Path, default=None, help=argparse_hidden())


def argparse_hidden():
    import argparse
    return argparse.SUPPRESS


def progress(message):
    print(f"[replicate] {message}", file=sys.stderr, flush=True)


def read_recording(path):
    """(time (n,), q (n, 9), meta dict or None, bed columns or None) of a recording CSV."""
    try:
        from . import recording as rec_mod
        rec = rec_mod.read_recording(path) if hasattr(rec_mod, "read_recording") else rec_mod.load(path)
        return np.asarray(rec.time), np.asarray(rec.q), getattr(rec, "meta", None), getattr(rec, "bed", None)
    except (ImportError, AttributeError):
        pass
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such recording")
    data = np.genfromtxt(path, delimiter=",", names=True)
    names = data.dtype.names or ()
    missing = [c for c in ("time",) + COORDINATES if c not in names]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}; expected time,{','.join(COORDINATES)}")
    q = np.stack([data[c] for c in COORDINATES], -1)
    if not np.all(np.isfinite(q)):
        i = int(np.flatnonzero(~np.all(np.isfinite(q), 1))[0])
        raise InputError(f"{path}: non-finite value at t = {data['time'][i]} s")
    meta_path = path.with_name("meta.json")
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else None
    bed = None
    if all(c in names for c in ("bed_dx", "bed_dy", "bed_theta")):
        bed = np.stack([data[c] for c in ("bed_dx", "bed_dy", "bed_theta")], -1)
    return np.asarray(data["time"]), q, meta, bed


def parse_noise(text):
    if text == "auto":
        return None
    try:
        pos, ang = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--noise {text!r}: expected auto or 'SIGMA_POS,SIGMA_ANGLE' [m, rad]") from None
    return np.array([pos, pos] + [ang] * 7)


def prepare(recording, body_path, bed_path, grid_hz, noise=None, athlete_fmu=None, bed_fmu=None):
    """A replication.Case from files: smoothing, phases, inverse dynamics, torque mapping."""
    from . import inverse
    t, q, meta, bed_cols = read_recording(recording)
    body = load_body(body_path)
    coef = load_bed(bed_path)
    p = params_from_body(body)
    inv = inverse.prepare(t, q, p, coef, noise=noise, meta=meta, bed_columns=bed_cols, where=str(recording))
    a, b = inv.window
    torque = replication.torque_mapping(inv, grid_hz, a, b)
    x0 = np.concatenate(inv.state(a))
    system = master.System.from_files(body, coef, x0, g=p.g, athlete_fmu=athlete_fmu, bed_fmu=bed_fmu)
    times = t[(t >= a) & (t <= b)]
    return replication.Case(inv=inv, torque=torque, system=system, times=times, grid_hz=grid_hz), t


def _csv(path, times, q):
    header = "time," + ",".join(COORDINATES)
    np.savetxt(path, np.column_stack([times, q]), delimiter=",", header=header, comments="", fmt="%.10g")


def _open_loop_q(case, ol, times):
    """Open-loop motion at `times`: the support run before the take-off, the flight run after."""
    q = np.full((times.size, 9), np.nan)
    sup = times < case.phases.takeoff
    q[sup] = replication.sample(ol["runs"]["support"], times[sup])
    q[~sup] = replication.sample(ol["runs"]["flight"], times[~sup])
    return q


def _prepare_out(out, force):
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not force:
        raise InputError(f"{out} exists and is not empty; pass --force to replace it")
    if out.exists() and not out.is_dir():
        raise InputError(f"{out} exists and is not a folder")
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    return out, tmp


def _commit_out(out, tmp):
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        out.rename(old)
    tmp.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def run(args):
    for name in ("step", "grid_hz"):
        v = getattr(args, name)
        if not (v > 0 and math.isfinite(v)):
            raise InputError(f"--{name.replace('_', '-')} = {v} must be > 0")
    coupling = master.Coupling(step=args.step, contact_step=args.contact_step, scheme=args.scheme,
                               iterative=args.iterative)
    cl = args.closed_loop.strip().lower()
    if cl not in ("auto", "off"):
        try:
            omega = float(cl)
        except ValueError:
            raise InputError(f"--closed-loop {args.closed_loop!r}: expected auto, off or a natural frequency [rad/s]") from None
        if not omega > 0:
            raise InputError(f"--closed-loop {omega}: the natural frequency must be > 0 rad/s")
    default_athlete, default_bed = fmu_pair(args.fmus)
    args.athlete_fmu = args.athlete_fmu or default_athlete
    args.bed_fmu = args.bed_fmu or default_bed
    for f in (args.athlete_fmu, args.bed_fmu):
        if not Path(f).is_file():
            raise InputError(f"{f}: no such FMU; run ./build.sh first")
    out, tmp = _prepare_out(args.out, args.force)
    try:
        report = replicate(args.recording, args.body, args.bed, coupling, args.grid_hz, cl,
                           parse_noise(args.noise), tmp, figures=not args.no_figures,
                           athlete_fmu=args.athlete_fmu, bed_fmu=args.bed_fmu)
        _commit_out(out, tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for line in report["summary"]:
        print(line)
    print(f"report: {out / 'replication.json'} (pictures and CSVs in {out})")
    return 0 if report["verdict"] == replication.REPLICATED else 1


def replicate(recording, body, bed, coupling, grid_hz, closed, noise, out_dir, figures=True,
              athlete_fmu=None, bed_fmu=None):
    """The main job into out_dir (an existing folder); returns the report dict (also replication.json)."""
    t_wall = time.perf_counter()
    progress(f"smoothing {recording} and inverse dynamics on a {grid_hz:g} Hz grid")
    case, t_all = prepare(recording, body, bed, grid_hz, noise, athlete_fmu, bed_fmu)
    ph = case.phases
    progress(f"phases: touchdown {ph.touchdown:.4f} s, take-off {ph.takeoff:.4f} s, landing {ph.landing:.4f} s")
    sim_progress = lambda t: progress(f"co-simulating, t = {t:.2f} s")  # noqa: E731
    progress("open loop, each phase from the smoothed state at its start")
    ol = replication.open_loop(case, coupling, progress=sim_progress)
    report = {"recording": str(recording), "body": str(body), "bed": str(bed),
              "coupling": {"step_s": coupling.step, "contact_step_s": coupling.contact_step,
                           "scheme": coupling.scheme, "iterative": coupling.iterative},
              "torque_grid_hz": grid_hz, "phases": ph.as_dict(),
              "open_loop": {"support": ol["support"], "flight": ol["flight"]}}
    checks = [{"check": "open-loop flight (paper): hip <= 5 mm, angles <= 1 deg", "gating": True,
               "passed": ol["flight"]["verdict"] == replication.REPLICATED}]
    sup = ol["support"]
    checks.append({"check": "open-loop support: hip <= 10 mm, angles <= 1 deg", "gating": False,
                   "passed": sup["verdict"] == replication.REPLICATED,
                   "within_s": sup["within_s"],
                   "error_e_folding_ms": sup.get("error_e_folding_ms"),
                   "why_not_gating": ("the support phase is unstable without feedback: the legs carry "
                                      "several body weights on a nearly straight knee, a buckling mode "
                                      "that grows from any small error (integration, spline, coupling) "
                                      "by e every few tens of milliseconds (error_e_folding_ms, fitted "
                                      "to the largest angle error between 0.01 and 5 deg)")})
    cl_res = None
    if closed != "off":
        if closed == "auto":
            progress("closed loop: searching the smallest joint stiffness that holds the support phase")
            omega_min, trials = replication.smallest_gain(case, coupling, progress=progress)
            report["gain_search"] = {"omega_min_rad_s": omega_min, "trials": trials,
                                     "tolerance": replication.SUPPORT.as_dict()}
            if omega_min is not None:
                kp, kd = replication.gains(case.p, omega_min, case.start(ph.touchdown)[:9])
                report["gain_search"]["kp_min"] = dict(zip(master.JOINTS, kp.round(3).tolist()))
                report["gain_search"]["kd_min"] = dict(zip(master.JOINTS, kd.round(4).tolist()))
            omega = GAIN_MARGIN * omega_min if omega_min is not None else FALLBACK_OMEGA
        else:
            omega = float(closed)
        progress(f"closed loop over the whole jump, natural frequency {omega:.3g} rad/s")
        c, cl_res, _ = replication.closed_loop(case, omega, coupling, progress=sim_progress)
        report["closed_loop"] = c
        checks.append({"check": "closed-loop jump: hip <= 20 mm, angles <= 5 deg", "gating": True,
                       "passed": c["verdict"] == replication.REPLICATED})
        checks.append({"check": "closed-loop feedback RMS <= 10 % of the inverse-dynamics RMS", "gating": True,
                       "passed": c["feedback_rms_ratio"] <= FEEDBACK_RMS_LIMIT,
                       "value": c["feedback_rms_ratio"]})
    report["checks"] = checks
    ok = all(ch["passed"] for ch in checks if ch["gating"])
    report["verdict"] = replication.REPLICATED if ok else replication.FAILURE
    efold = sup.get("error_e_folding_ms")
    summary = [replication.summary_line(ol["flight"]), replication.summary_line(sup) +
               f"; stays within tolerance for {1e3 * sup['within_s']:.0f} ms" +
               (f"; its error grows by e every {efold:.0f} ms (unstable without feedback)" if efold else "")]
    if "closed_loop" in report:
        c = report["closed_loop"]
        summary.append(replication.summary_line(c) + f"; omega {c['omega']:.3g} rad/s, feedback RMS "
                       f"{100 * c['feedback_rms_ratio']:.2g} % of inverse dynamics")
    summary.append(f"verdict: {report['verdict']}")
    report["summary"] = summary
    times = case.times
    q_meas = case.q_ref(times)
    q_ol = _open_loop_q(case, ol, times)
    _csv(out_dir / "simulated_open_loop.csv", times, q_ol)
    runs = [("open loop", q_ol)]
    if cl_res is not None:
        q_cl = replication.sample(cl_res, times)
        _csv(out_dir / "simulated_closed_loop.csv", times, q_cl)
        runs.append(("closed loop", q_cl))
    if figures:
        progress("pictures")
        from . import replication_figures as rf
        switches = [ph.touchdown, ph.takeoff, ph.landing]
        rf.stick_figures(out_dir / "stick_figures.png", case.p, times, q_meas, runs)
        rf.motion_characteristics(out_dir / "motion_characteristics.png", case.p, times, q_meas, runs, switches)
        rf.errors_plot(out_dir / "errors.png", times, q_meas, runs, switches)
        rf.animation(out_dir / "animation.gif", case.p, times, q_meas, runs[-1][1], label=runs[-1][0])
    report["wall_time_s"] = time.perf_counter() - t_wall
    (out_dir / "replication.json").write_text(json.dumps(_finite(report), indent=2, default=_json_default) + "\n")
    return report


def _finite(o):
    """The report with inf/nan replaced by None (strict JSON)."""
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, (float, np.floating)) and not math.isfinite(float(o)):
        return None
    return o


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, float) and math.isinf(o):
        return None
    raise TypeError(f"not JSON-able: {type(o).__name__}")
