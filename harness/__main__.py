"""`python -m harness` is the `somersault` command."""

import sys

from .cli import main

sys.exit(main())
