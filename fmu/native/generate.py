"""Generate the native FMUs' modelDescription.xml and C variable tables from somersault_physics.interface.

One source, so the native FMUs cannot drift from the pythonfmu ones: the value reference of a
variable is its 0-based position in interface.ATHLETE / interface.BED (pythonfmu numbers by
registration order), and names, causalities, units, descriptions and start values are copied.

    python fmu/native/generate.py OUT_DIR     writes OUT_DIR/{Athlete,Bed}/{modelDescription.xml,<model>_vars.h}
"""

import argparse
import hashlib
import re
import sys
import uuid
from pathlib import Path
from xml.sax.saxutils import quoteattr

from somersault_physics import __version__, interface
from somersault_physics.model import COORDINATES, RATES

HERE = Path(__file__).resolve().parent
GENERATOR = "fmu/native/generate.py"

# Parameters that may change between steps (the rest are fixed after initialization), as in
# fmu/athlete_fmu.py and fmu/bed_fmu.py; the test compares both modelDescriptions.
TUNABLE = {"Athlete": ("rk4_substep", "max_speed", "max_rate"), "Bed": ()}
BOOLEANS = ("in_contact",)
# ModelStructure, as fmu/build_fmus.py writes it for the pythonfmu FMUs (a test compares them).
# Outputs: the Athlete's depend on its state only (no direct feedthrough); each Bed output on the
# inputs of its formula in the bed law. Contact is ankle_y < surface_y, so every Bed output depends
# on ankle_y; Rx on dx = ankle_x - touchdown x (the touchdown point is discrete state) and dx'.
BED_OUTPUT_INPUTS = {
    "bed_Rx": ("ankle_x", "ankle_y", "ankle_vx"),
    "bed_Ry": ("ankle_y", "ankle_vy"),
    "bed_MA": ("ankle_y", "phi_foot", "w_foot"),
    "in_contact": ("ankle_y",),
    "deflection": ("ankle_y",),
}
BED_OUTPUT_PARAMETERS = {
    "bed_Rx": ("kx", "cx", "surface_y"),
    "bed_Ry": ("ky2", "ky1", "cy2", "cy1", "surface_y"),
    "bed_MA": ("ktheta_slope", "ktheta_offset", "c_theta", "surface_y"),
    "in_contact": ("surface_y",),
    "deflection": ("surface_y",),
}
BODY_FIELDS = ("mass", "inertia", "com", "length", "shoulder", "neck")


def _athlete_initial_dependencies():
    """Athlete outputs in Initialization Mode on the parameters (structural, from model.py)."""
    body = [e[0] for e in interface.ATHLETE if e[1] == "parameter" and "_" in e[0]
            and e[0].split("_")[-1] in BODY_FIELDS]
    no_inertia = [n for n in body if not n.endswith("_inertia")]
    angles = [f"{c}_start" for c in COORDINATES[2:]]
    rates = [f"{r}_start" for r in RATES[2:]]
    legs = ["phi_thigh_start", "phi_shank_start", "thigh_length", "shank_length"]
    deps = {c: (f"{c}_start",) for c in COORDINATES + RATES}
    deps["ankle_x"] = ("x_hip_start", *legs)
    deps["ankle_y"] = ("y_hip_start", *legs)
    deps["ankle_vx"] = ("vx_hip_start", *legs, "w_thigh_start", "w_shank_start")
    deps["ankle_vy"] = ("vy_hip_start", *legs, "w_thigh_start", "w_shank_start")
    deps["com_x"] = ("x_hip_start", *angles, *no_inertia)
    deps["com_y"] = ("y_hip_start", *angles, *no_inertia)
    deps["angular_momentum"] = (*angles, *rates, *body)
    deps["energy"] = ("y_hip_start", *angles, "vx_hip_start", "vy_hip_start", *rates, *body, "g")
    return deps


def dependencies(model):
    """(outputs, initial): {output: names it depends on} at communication points and at initialization."""
    if model == "Athlete":
        outputs = {e[0]: () for e in interface.ATHLETE if e[1] == "output"}
        return outputs, _athlete_initial_dependencies()
    initial = {k: BED_OUTPUT_INPUTS[k] + BED_OUTPUT_PARAMETERS[k] for k in BED_OUTPUT_INPUTS}
    return dict(BED_OUTPUT_INPUTS), initial


# Source files of each FMU, in compile order (all in sources/).
SOURCES = {"Athlete": ("fmi2_slave.c", "athlete.c"), "Bed": ("fmi2_slave.c", "bed.c")}
HEADERS = ("slave.h", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
DESCRIPTIONS = {
    "Athlete": ("Planar 7-segment trampolinist (Blajer & Czaplicki 2001), 9 coordinates, joint torques "
                "and bed reaction in; fixed-step RK4 sub-steps per doStep (native C)"),
    "Bed": ("Weightless trampoline bed (Blajer & Czaplicki 2001, Appendix A): reaction on the ankle "
            "and foot from the ankle state, touchdown point held from first contact (native C)"),
}
STOP_TIME = {"Athlete": 1.0, "Bed": 1.0}
STEP_SIZE = 1e-3  # [s] default communication step

# SI base units of the unit symbols used in interface.py (FMI 2.0 BaseUnit exponents).
_SYMBOLS = {"kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "rad": {"rad": 1},
            "N": {"kg": 1, "m": 1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2}}


def base_unit(unit):
    """SI exponents {kg, m, s, rad} of a unit string like 'N.m/(rad.m)' or 'kg.m2/s'."""
    num, _, den = unit.partition("/")
    exps = {}
    for part, sign in ((num, 1), (den.strip("()"), -1)):
        for token in filter(None, part.split(".")):
            match = re.fullmatch(r"([A-Za-z]+)(\d*)", token)
            if match is None or match.group(1) not in _SYMBOLS:
                raise ValueError(f"unit {unit!r}: unknown symbol {token!r}; known: {', '.join(_SYMBOLS)}")
            power = int(match.group(2) or 1)
            for base, e in _SYMBOLS[match.group(1)].items():
                exps[base] = exps.get(base, 0) + sign * power * e
    return {k: v for k, v in exps.items() if v}


def variables(model):
    """The variable table of one model: list of dicts in value-reference order."""
    table = {"Athlete": interface.ATHLETE, "Bed": interface.BED}[model]
    out = []
    for vr, (name, causality, unit, description, start) in enumerate(table):
        vtype = "Boolean" if name in BOOLEANS else "Real"
        if causality == "parameter":
            variability = "tunable" if name in TUNABLE[model] else "fixed"
        elif vtype == "Boolean":
            variability = "discrete"
        else:
            variability = "continuous"
        if vtype == "Real" and not unit:
            raise ValueError(f"{model}.{name}: a Real needs a unit")
        out.append(dict(name=name, vr=vr, causality=causality, unit=unit, description=description,
                        start=start, type=vtype, variability=variability))
    return out


def guid(model):
    """A GUID fixed by the variable table (the same table gives the same GUID)."""
    digest = hashlib.sha256(repr((model, variables(model), __version__)).encode()).hexdigest()
    return "{" + str(uuid.UUID(digest[:32])) + "}"


def _start_text(v):
    if v["type"] == "Boolean":
        return "true" if v["start"] else "false"
    return repr(float(v["start"]))


def model_description(model):
    """The modelDescription.xml text of one native FMU."""
    vs = variables(model)
    index = {v["name"]: i + 1 for i, v in enumerate(vs)}  # ScalarVariable index, 1-based
    units = sorted({v["unit"] for v in vs if v["type"] == "Real"})
    a = quoteattr
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<!-- Generated by {GENERATOR} from somersault_physics/interface.py; do not edit. -->',
             f'<fmiModelDescription fmiVersion="2.0" modelName="{model}" guid="{guid(model)}"',
             f'  description={a(DESCRIPTIONS[model])}',
             f'  author="somersault-fmu" version="{__version__}"',
             f'  generationTool="somersault-fmu {__version__} native C ({GENERATOR})"',
             '  variableNamingConvention="structured" numberOfEventIndicators="0">',
             f'  <CoSimulation modelIdentifier="{model}" needsExecutionTool="false"',
             '    canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false"',
             '    maxOutputDerivativeOrder="0" canRunAsynchronuously="false"',
             '    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"',
             '    canGetAndSetFMUstate="true" canSerializeFMUstate="true"',
             '    providesDirectionalDerivative="false">',
             '    <SourceFiles>']
    lines += [f'      <File name="{f}"/>' for f in SOURCES[model]]
    lines += ['    </SourceFiles>', '  </CoSimulation>', '  <UnitDefinitions>']
    for u in units:
        base = " ".join(f'{k}="{e}"' for k, e in base_unit(u).items())
        lines.append(f'    <Unit name={a(u)}><BaseUnit {base}/></Unit>' if base
                     else f'    <Unit name={a(u)}/>')
    lines += ['  </UnitDefinitions>', '  <LogCategories>',
              '    <Category name="logStatusWarning" description="warnings"/>',
              '    <Category name="logStatusDiscard" description="discarded steps: faults of a doStep"/>',
              '    <Category name="logStatusError" description="errors: bad calls, non-finite or illegal values"/>',
              '    <Category name="logAll" description="every message"/>',
              '  </LogCategories>',
              f'  <DefaultExperiment startTime="0.0" stopTime="{STOP_TIME[model]!r}" stepSize="{STEP_SIZE!r}"/>',
              '  <ModelVariables>']
    for i, v in enumerate(vs):
        attrs = (f'name="{v["name"]}" valueReference="{v["vr"]}" description={a(v["description"])} '
                 f'causality="{v["causality"]}" variability="{v["variability"]}"')
        if v["causality"] == "parameter":
            attrs += ' initial="exact"'
        elif v["causality"] == "output":
            attrs += ' initial="calculated"'
        inner = f' unit={a(v["unit"])}' if v["type"] == "Real" else ""
        if v["causality"] != "output":
            inner += f' start="{_start_text(v)}"'
        lines += [f'    <!-- index {i + 1} -->', f'    <ScalarVariable {attrs}>',
                  f'      <{v["type"]}{inner}/>', '    </ScalarVariable>']
    lines += ['  </ModelVariables>', '  <ModelStructure>']
    outputs, initial = dependencies(model)
    names = [v["name"] for v in vs if v["causality"] == "output"]
    if set(outputs) != set(names) or set(initial) != set(names):
        raise ValueError(f"{model}: the dependency tables must name exactly the outputs {names}")
    for element, deps in (("Outputs", outputs), ("InitialUnknowns", initial)):
        lines.append(f'    <{element}>')
        for name in names:
            listed = " ".join(str(index[d]) for d in sorted(deps[name], key=index.get))
            lines.append(f'      <Unknown index="{index[name]}" dependencies="{listed}"/>')
        lines.append(f'    </{element}>')
    lines += ['  </ModelStructure>', '</fmiModelDescription>', '']
    return "\n".join(lines)


def _c_string(text):
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def c_table(model):
    """The C header with the variable table of one model (value references, names, starts)."""
    vs = variables(model)
    low = model.lower()
    up = model.upper()
    causality = {"parameter": "CA_PARAMETER", "input": "CA_INPUT", "output": "CA_OUTPUT"}
    lines = [f"/* Generated by {GENERATOR} from somersault_physics/interface.py; do not edit. */",
             f"#ifndef {up}_VARS_H", f"#define {up}_VARS_H", "", '#include "slave.h"', "",
             f'#define {up}_IDENTIFIER "{model}"', f'#define {up}_GUID "{guid(model)}"',
             f"#define {up}_N_VARS {len(vs)}", "", "/* value references */", "enum {"]
    lines += [f"    VR_{v['name']} = {v['vr']}," for v in vs]
    lines += ["};", "", f"static const char *const {low}_names[{up}_N_VARS] = {{"]
    lines += [f"    {_c_string(v['name'])}," for v in vs]
    lines += ["};", "", f"static const char *const {low}_units[{up}_N_VARS] = {{"]
    lines += [f"    {_c_string(v['unit'])}," for v in vs]
    lines += ["};", "", f"static const signed char {low}_types[{up}_N_VARS] = {{"]
    lines += [f"    {'VT_BOOLEAN' if v['type'] == 'Boolean' else 'VT_REAL'},  /* {v['name']} */" for v in vs]
    lines += ["};", "", f"static const signed char {low}_causality[{up}_N_VARS] = {{"]
    lines += [f"    {causality[v['causality']]},  /* {v['name']} */" for v in vs]
    lines += ["};", "", f"static const signed char {low}_tunable[{up}_N_VARS] = {{"]
    lines += [f"    {1 if v['variability'] == 'tunable' else 0},  /* {v['name']} */" for v in vs]
    lines += ["};", "", "/* start values of parameters and inputs (0 for outputs, which are calculated) */",
              f"static const double {low}_start[{up}_N_VARS] = {{"]
    for v in vs:
        s = 0.0 if v["start"] is None else float(v["start"])
        lines.append(f"    {s!r},  /* {v['name']} [{v['unit']}] */")
    lines += ["};", "", f"#endif /* {up}_VARS_H */", ""]
    return "\n".join(lines)


def write(model, out_dir):
    """Write modelDescription.xml and <model>_vars.h of one model into out_dir; return the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in (("modelDescription.xml", model_description(model)),
                       (f"{model.lower()}_vars.h", c_table(model))):
        path = out_dir / name
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(path)
        paths.append(path)
    return paths


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="output directory (one sub-directory per model)")
    args = parser.parse_args(argv)
    for model in ("Athlete", "Bed"):
        for path in write(model, args.out / model):
            print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
