"""The `somersault` command line: one sub-command per module.

Each sub-command module has `configure(parser)` (adds its arguments) and `run(args) -> int`.
Exit codes: 0 done, 1 done but a check failed, 2 bad input or usage (message on stderr).
"""

import argparse
import importlib
import sys

COMMANDS = {
    "synthesize": ("harness.synthesize_cli", "make a reference recording with known torques"),
    "inverse": ("harness.inverse_cli", "recording -> torques and Eq. 7 residuals"),
    "replicate": ("harness.replicate_cli", "the main job: recording -> torques -> co-simulation -> report"),
    "study": ("harness.study_cli", "control-error sweeps"),
    "check": ("harness.check_cli", "compare a result with a reference"),
    "bench": ("harness.bench", "the benchmark table"),
    "body": ("harness.body_cli", "make a body file from body mass, stature and sex (de Leva 1996)"),
}


class InputError(Exception):
    """Bad input: the message names the file, column or variable, time and what was expected."""


def main(argv=None):
    parser = argparse.ArgumentParser(prog="somersault", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = {}
    for name, (module_name, help_text) in COMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # a sub-command not built yet
        modules[name] = module
        module.configure(sub.add_parser(name, help=help_text, description=help_text))
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(modules[args.command].run(args) or 0)
    except (InputError, ValueError, OSError) as exc:
        print(f"somersault {args.command}: error: {exc}", file=sys.stderr)
        return 2
