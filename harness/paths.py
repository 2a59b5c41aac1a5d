"""Where the repository keeps its data and build products."""

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
BODIES = DATA / "bodies"
RECORDINGS = DATA / "recordings"
BED_FILE = DATA / "bed" / "paper.json"
SEGMENT_TABLE = DATA / "anthropometry" / "deleva1996_table4.csv"
BUILD = ROOT / "build"
ATHLETE_FMU = BUILD / "Athlete.fmu"
BED_FMU = BUILD / "Bed.fmu"
DEFAULT_BODY = BODIES / "default.json"
NATIVE_BUILD = BUILD / "native"
NATIVE_ATHLETE_FMU = NATIVE_BUILD / "Athlete.fmu"
NATIVE_BED_FMU = NATIVE_BUILD / "Bed.fmu"
FMU_KINDS = ("pythonfmu", "native")
FMU_KIND_VARIABLE = "SOMERSAULT_FMUS"  # environment switch: pythonfmu (default) or native


def fmu_pair(kind=None):
    """(Athlete.fmu, Bed.fmu) paths of one kind; the default comes from $SOMERSAULT_FMUS, else pythonfmu."""
    kind = kind or os.environ.get(FMU_KIND_VARIABLE) or "pythonfmu"
    if kind not in FMU_KINDS:
        raise ValueError(f"FMU kind {kind!r} (from --fmus or ${FMU_KIND_VARIABLE}) must be one of {', '.join(FMU_KINDS)}")
    return (ATHLETE_FMU, BED_FMU) if kind == "pythonfmu" else (NATIVE_ATHLETE_FMU, NATIVE_BED_FMU)
