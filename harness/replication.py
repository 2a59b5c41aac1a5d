"""Replication check: simulated against smoothed recorded motion, per coordinate and per phase.

For each phase [t_start, t_end] and each coordinate: RMS and maximum error, the time of the
maximum and the first time the error exceeds its tolerance (positions in m, the seven angles in
rad; reported in mm and deg). The hip is also checked as a point (|(dx, dy)|). The verdict is
"replicated" when no error exceeds its tolerance, else "inverse dynamics simulation failure" with
the coordinate, the time it first left the band and the largest error (the paper's term, Sec. 5).
"""

import math
from dataclasses import dataclass

import numpy as np

from somersault_physics.model import COORDINATES

REPLICATED = "replicated"
FAILURE = "inverse dynamics simulation failure"
DEG = 180.0 / math.pi


@dataclass(frozen=True)
class Tolerance:
    """Largest allowed errors: position [m] (hip x, y and the hip point) and angle [rad]."""

    position: float
    angle: float

    def for_coordinate(self, name):
        return self.position if name in ("x_hip", "y_hip", "hip") else self.angle

    def as_dict(self):
        return {"position_mm": self.position * 1e3, "angle_deg": self.angle * DEG}


# The numbers: the paper's flight criterion, the support phase's band, the closed loop's band.
FLIGHT = Tolerance(position=5e-3, angle=math.radians(1.0))
SUPPORT = Tolerance(position=1e-2, angle=math.radians(1.0))
CLOSED_LOOP = Tolerance(position=2e-2, angle=math.radians(5.0))


def _scale(name):
    """(factor to display units, unit) for a coordinate name."""
    return (1e3, "mm") if name in ("x_hip", "y_hip", "hip") else (DEG, "deg")


def errors(q_sim, q_ref):
    """Per-coordinate errors (n, 9) and the hip point error (n,) [m, rad]."""
    e = np.asarray(q_sim, dtype=float) - np.asarray(q_ref, dtype=float)
    return e, np.hypot(e[:, 0], e[:, 1])


def compare(t, q_sim, q_ref, t_start, t_end, tol, name="phase"):
    """Compare simulated q_sim (n, 9) with reference q_ref (n, 9) at times t (n,) [s] within [t_start, t_end].

    Returns a JSON-able dict: phase name, interval, tolerance, per coordinate {rms, max, t_max,
    first_exceeded, unit}, `within_s` (time from t_start until the first tolerance is exceeded, or
    the whole phase), and the verdict with `worst` (largest error relative to its tolerance).
    """
    t = np.asarray(t, dtype=float)
    sel = (t >= t_start - 1e-9) & (t <= t_end + 1e-9)
    if np.count_nonzero(sel) < 2:
        raise ValueError(f"{name}: fewer than two samples in [{t_start:.6g}, {t_end:.6g}] s")
    e, hip = errors(np.asarray(q_sim)[sel], np.asarray(q_ref)[sel])
    ts = t[sel]
    if not np.all(np.isfinite(e)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(e), axis=1))[0])
        e = np.where(np.isfinite(e), e, np.inf)
        hip = np.where(np.isfinite(hip), hip, np.inf)
        note = f"simulation not finite from t = {ts[bad]:.4f} s"
    else:
        note = None
    columns = list(COORDINATES) + ["hip"]
    values = [e[:, i] for i in range(9)] + [hip]
    per = {}
    first_any = math.inf
    worst = None
    for c, v in zip(columns, values):
        a = np.abs(v)
        k, unit = _scale(c)
        lim = tol.for_coordinate(c)
        over = np.flatnonzero(a > lim)
        first = float(ts[over[0]]) if over.size else None
        i_max = int(np.argmax(a))
        rms = float(np.sqrt(np.mean(np.square(np.where(np.isfinite(a), a, 0.0))))) if np.all(np.isfinite(a)) else math.inf
        per[c] = {"rms": rms * k, "max": float(a[i_max]) * k, "t_max": float(ts[i_max]),
                  "first_exceeded": first, "tolerance": lim * k, "unit": unit}
        if first is not None:
            first_any = min(first_any, first)
        ratio = float(a[i_max]) / lim
        if worst is None or ratio > worst["ratio"]:
            worst = {"coordinate": c, "max": float(a[i_max]) * k, "unit": unit, "t_max": float(ts[i_max]),
                     "first_exceeded": first, "ratio": ratio}
    replicated = math.isinf(first_any)
    out = {"phase": name, "t_start": float(t_start), "t_end": float(t_end), "tolerance": tol.as_dict(),
           "coordinates": per, "within_s": float((first_any if not replicated else ts[-1]) - t_start),
           "verdict": REPLICATED if replicated else FAILURE, "worst": worst}
    if note:
        out["note"] = note
    if not replicated:
        w = worst
        first = per[w["coordinate"]]["first_exceeded"]
        out["where"] = (f"{w['coordinate']} leaves the {per[w['coordinate']]['tolerance']:.3g} {w['unit']} band at "
                        f"t = {first:.4f} s and reaches {w['max']:.3g} {w['unit']} at t = {w['t_max']:.4f} s")
    return out


def summary_line(c):
    """One line for a comparison dict: verdict, largest hip and angle errors."""
    per = c["coordinates"]
    ang = max(per[n]["max"] for n in COORDINATES[2:])
    text = (f"{c['phase']} [{c['t_start']:.3f}, {c['t_end']:.3f}] s: {c['verdict']}; max hip "
            f"{per['hip']['max']:.3g} mm, max angle {ang:.3g} deg")
    if c["verdict"] != REPLICATED:
        text += f" ({c['where']})"
    return text


def torque_rms_ratio(fb, tau_id):
    """RMS of the feedback torques over RMS of the inverse-dynamics torques (all joints together)."""
    fb, tau_id = np.asarray(fb, dtype=float), np.asarray(tau_id, dtype=float)
    den = math.sqrt(float(np.mean(tau_id ** 2)))
    return math.sqrt(float(np.mean(fb ** 2))) / den if den > 0 else math.inf


def coupling_error(q_a, q_b):
    """Largest hip position difference [m] and largest angle difference [rad] between two runs (n, 9)."""
    e = np.abs(np.asarray(q_a, dtype=float) - np.asarray(q_b, dtype=float))
    return float(np.max(np.hypot(e[:, 0], e[:, 1]))), float(np.max(e[:, 2:]))
