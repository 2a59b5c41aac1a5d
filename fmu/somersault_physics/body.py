"""The 7-segment body: read and check a body file, flatten it to FMU parameters.

Segment order follows the paper's angles phi1..phi7: trunk, thigh, shank, foot, upper arm,
forearm with hand, head with neck. Paired segments (legs, arms) are both sides together.
All values SI: mass [kg], inertia about the segment's centre of mass [kg m^2], distances [m];
`com` is measured from the segment's proximal joint (hip, hip, knee, ankle, shoulder, elbow, neck).
"""

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

SEGMENTS = ("trunk", "thigh", "shank", "foot", "upper_arm", "forearm", "head")

# Required fields of each segment; "length" is the distance to the distal joint. The trunk carries
# the distances from the hip to the shoulder and to the neck joint instead.
REQUIRED = {
    "trunk": ("mass", "inertia", "com", "shoulder", "neck"),
    "thigh": ("mass", "inertia", "com", "length"),
    "shank": ("mass", "inertia", "com", "length"),
    "foot": ("mass", "inertia", "com"),
    "upper_arm": ("mass", "inertia", "com", "length"),
    "forearm": ("mass", "inertia", "com"),
    "head": ("mass", "inertia", "com"),
}
# Optional drawing lengths (ankle-toe tip, elbow-wrist, neck joint-vertex); they do not enter the
# dynamics. When absent, twice the centre-of-mass distance is used for drawing.
OPTIONAL = {"foot": ("length",), "forearm": ("length",), "head": ("length",)}

UNITS = {"mass": "kg", "inertia": "kg.m2", "com": "m", "length": "m", "shoulder": "m", "neck": "m"}


class BodyError(ValueError):
    """A body file or body value that cannot describe a human body."""


@dataclass(frozen=True)
class Body:
    """Segment parameters of the planar trampolinist, as in the body file."""

    name: str
    segments: dict
    source: str = field(default="", compare=False)

    def __post_init__(self):
        check_segments(self.segments, self.source or self.name)

    def value(self, segment, key):
        """One parameter, e.g. body.value("trunk", "mass") [SI]."""
        return float(self.segments[segment][key])

    def drawing_length(self, segment):
        """Length used to draw a segment whose distal end is not a joint of the model [m]."""
        seg = self.segments[segment]
        return float(seg["length"]) if "length" in seg else 2.0 * float(seg["com"])

    @property
    def total_mass(self):
        return sum(self.value(s, "mass") for s in SEGMENTS)

    def to_parameters(self):
        """Flat {"trunk_mass": ..., ...} dictionary of the dynamic parameters (FMU names)."""
        return {f"{s}_{k}": self.value(s, k) for s in SEGMENTS for k in REQUIRED[s]}

    @classmethod
    def from_parameters(cls, params, name="body"):
        """Inverse of `to_parameters`; extra keys are ignored."""
        segments = {s: {k: params[f"{s}_{k}"] for k in REQUIRED[s]} for s in SEGMENTS}
        return cls(name=name, segments=segments)

    def to_json(self):
        return {"name": self.name, "segments": self.segments}


def check_segments(segments, where="body"):
    """Raise BodyError naming segment, field, value and what is allowed; return None if the body is valid."""
    if not isinstance(segments, dict):
        raise BodyError(f"{where}: 'segments' must be an object with keys {', '.join(SEGMENTS)}")
    missing = [s for s in SEGMENTS if s not in segments]
    if missing:
        raise BodyError(f"{where}: missing segment(s) {', '.join(missing)}; expected {', '.join(SEGMENTS)}")
    unknown = [s for s in segments if s not in SEGMENTS]
    if unknown:
        raise BodyError(f"{where}: unknown segment(s) {', '.join(unknown)}; expected {', '.join(SEGMENTS)}")
    for s in SEGMENTS:
        seg = segments[s]
        allowed = REQUIRED[s] + OPTIONAL.get(s, ())
        for k in REQUIRED[s]:
            if k not in seg:
                raise BodyError(f"{where}: segment '{s}' has no '{k}' [{UNITS[k]}]")
        for k in seg:
            if k not in allowed:
                raise BodyError(f"{where}: segment '{s}' has unknown field '{k}'; allowed: {', '.join(allowed)}")
        for k in seg:
            v = seg[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise BodyError(f"{where}: {s}.{k} = {v!r} must be a number [{UNITS[k]}]")
            if not math.isfinite(v) or v <= 0.0:
                raise BodyError(f"{where}: {s}.{k} = {v!r} must be positive and finite [{UNITS[k]}]")
        # The centre of mass lies inside the segment: before its distal joint.
        end_key = {"trunk": "neck"}.get(s, "length")
        if end_key in seg and not seg["com"] < seg[end_key]:
            raise BodyError(
                f"{where}: {s}.com = {seg['com']} m must be less than {s}.{end_key} = {seg[end_key]} m "
                "(the centre of mass lies inside the segment)")
    trunk = segments["trunk"]
    if not trunk["shoulder"] <= trunk["neck"]:
        raise BodyError(f"{where}: trunk.shoulder = {trunk['shoulder']} m must not exceed trunk.neck = "
                        f"{trunk['neck']} m (the shoulders lie between the hip and the neck joint)")


def load_body(path):
    """Read and check a body file (DESIGN.md format); errors name the file."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise BodyError(f"{path}: no such body file") from None
    except json.JSONDecodeError as exc:
        raise BodyError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or "segments" not in data:
        raise BodyError(f"{path}: a body file is an object with 'name' and 'segments'")
    return Body(name=str(data.get("name", path.stem)), segments=data["segments"], source=str(path))


def save_body(body, path):
    """Write a body file atomically (temporary file, then rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(body.to_json(), indent=2) + "\n")
    tmp.replace(path)
