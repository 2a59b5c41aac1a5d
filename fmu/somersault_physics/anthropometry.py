"""A 7-segment body from body mass, stature and sex (de Leva 1996, Zatsiorsky-Seluyanov adjusted).

Composition of the paper's segments from de Leva's Table 4 (the rows named in SEGMENT_ROWS):
- trunk: CERV-MIDH row for mass, centre of mass and inertia; hip H = MIDH, neck joint W = CERV
  (trunk.neck = CERV-MIDH length), shoulder S = MIDS (trunk.shoulder = MIDS-MIDH length);
- head with neck: VERT-CERV row, measured from the neck joint CERV (com = (1 - f) L);
- thigh HJC-KJC, shank KJC-AJC (joint centres at both ends), upper arm SJC-EJC;
- forearm with hand: forearm EJC-WJC and hand WJC-MET3 lumped by the parallel-axis theorem;
- foot HEEL-TTIP, measured from the ankle, which is taken above the heel-toe line at
  ANKLE_ON_FOOT = 0.19 of the foot length from the heel (the planar model's foot is a line through
  the ankle joint centre);
- legs and arms: both sides summed (mass and inertia doubled, distances unchanged).
Lengths are scaled from de Leva's reference subjects by stature / reference stature.

Radius of gyration: the somersault axis is normal to the sagittal plane (medio-lateral). In de
Leva's table the 'transverse' column is the one about that axis: the trunk, wider than it is deep,
has the smaller radius about the medio-lateral axis (r_trans 0.306 < r_sag 0.328), and the head,
deeper than it is wide, the larger (0.315 > 0.303); only the medio-lateral reading makes both
consistent with the segments' shapes. RADIUS_COLUMN names the column used.
"""

import csv
from pathlib import Path

from .body import Body

REFERENCE_STATURE = {"male": 1.741, "female": 1.735}  # [m], de Leva's reference subjects
RADIUS_COLUMN = "r_trans"
ANKLE_ON_FOOT = 0.19
SEGMENT_ROWS = {"trunk": "CERV-MIDH", "shoulder": "MIDS-MIDH", "head": "VERT-CERV", "thigh": "HJC-KJC",
                "shank": "KJC-AJC", "upper_arm": "SJC-EJC", "forearm": "EJC-WJC", "hand": "WJC-MET3",
                "foot": "HEEL-TTIP"}


def read_segment_table(path):
    """Read a de Leva style table (CSV, '#' comments) into {(endpoints, sex): row dict}."""
    path = Path(path)
    lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    table = {}
    for i, row in enumerate(csv.DictReader(lines), start=2):
        try:
            table[(row["endpoints"], row["sex"])] = {
                k: float(row[k]) for k in ("L_mm", "mass", "com", "r_sag", "r_trans", "r_long")}
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: data row {i - 1}: {exc}") from None
    return table


def body_from_table(table, mass, stature, sex, name=None):
    """Body of `mass` [kg] and `stature` [m] of `sex` ("male" or "female") from de Leva's table."""
    if sex not in REFERENCE_STATURE:
        raise ValueError(f"sex = {sex!r} must be 'male' or 'female'")
    if not 20.0 <= mass <= 250.0:
        raise ValueError(f"body mass = {mass} kg is outside 20-250 kg")
    if not 1.0 <= stature <= 2.5:
        raise ValueError(f"stature = {stature} m is outside 1.0-2.5 m")
    k = stature / REFERENCE_STATURE[sex]

    def row(key):
        try:
            return table[(SEGMENT_ROWS[key], sex)]
        except KeyError:
            raise ValueError(f"segment table has no row {SEGMENT_ROWS[key]} for {sex}") from None

    def seg(key, from_distal=False, pairs=1):
        r = row(key)
        length = r["L_mm"] / 1000.0 * k
        m = r["mass"] * mass
        com = (1.0 - r["com"] if from_distal else r["com"]) * length
        inertia = m * (r[RADIUS_COLUMN] * length) ** 2
        return dict(mass=pairs * m, inertia=pairs * inertia, com=com, length=length)

    trunk = seg("trunk", from_distal=True)          # CERV-MIDH, measured from MIDH (the hip)
    shoulder = row("shoulder")["L_mm"] / 1000.0 * k
    head = seg("head", from_distal=True)            # VERT-CERV, measured from CERV (the neck joint)
    thigh, shank, upper_arm = seg("thigh", pairs=2), seg("shank", pairs=2), seg("upper_arm", pairs=2)
    fore, hand = seg("forearm", pairs=2), seg("hand", pairs=2)
    m_fh = fore["mass"] + hand["mass"]
    hand_com = fore["length"] + hand["com"]
    c_fh = (fore["mass"] * fore["com"] + hand["mass"] * hand_com) / m_fh
    J_fh = (fore["inertia"] + fore["mass"] * (fore["com"] - c_fh) ** 2
            + hand["inertia"] + hand["mass"] * (hand_com - c_fh) ** 2)
    foot = seg("foot", pairs=2)
    heel_to_ankle = ANKLE_ON_FOOT * foot["length"]
    segments = {
        "trunk": dict(mass=trunk["mass"], inertia=trunk["inertia"], com=trunk["com"],
                      shoulder=shoulder, neck=trunk["length"]),
        "thigh": thigh,
        "shank": shank,
        "foot": dict(mass=foot["mass"], inertia=foot["inertia"], com=foot["com"] - heel_to_ankle,
                     length=foot["length"] - heel_to_ankle),
        "upper_arm": upper_arm,
        "forearm": dict(mass=m_fh, inertia=J_fh, com=c_fh, length=fore["length"]),
        "head": head,
    }
    segments = {s: {f: float(f"{v:.6g}") for f, v in d.items()} for s, d in segments.items()}
    return Body(name=name or f"{sex} {mass:g} kg {stature:g} m (de Leva 1996)", segments=segments)
