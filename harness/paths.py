"""Where the repository keeps its data and build products."""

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
