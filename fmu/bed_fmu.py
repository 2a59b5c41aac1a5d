"""pythonfmu entry module of Bed.fmu (resources/slavemodule.txt names it); the slave is bed_slave.

Kept tiny on purpose, for the same pythonfmu 0.7.0 loader behaviour as athlete_fmu (the source is
re-executed for every instance, the classes it creates are never freed, and one reference to this
module's globals is dropped per instance: `_globals_anchor` holds one back).
"""

from bed_slave import BedSlave


class Bed(BedSlave):
    """Bed.fmu: the weightless trampoline bed; see bed_slave.BedSlave."""

    def _globals_anchor(self):
        return None
