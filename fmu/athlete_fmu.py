"""pythonfmu entry module of Athlete.fmu (resources/slavemodule.txt names it); the slave is athlete_slave.

Kept tiny on purpose: pythonfmu 0.7.0 imports this module once, then re-executes its source for
every fmi2Instantiate to find the class with Fmi2Slave deepest in its MRO, and never frees the
classes that re-execution creates. A short class here keeps that to a few kB per instance instead
of a copy of the whole slave. The same loader drops one reference to this module's globals per
instance; `_globals_anchor` is a function, so each leaked class holds one back and the count stays
balanced (without it the module dictionary is freed while in use and the process aborts).
"""

from athlete_slave import AthleteSlave


class Athlete(AthleteSlave):
    """Athlete.fmu: the planar 9-DOF trampolinist; see athlete_slave.AthleteSlave."""

    def _globals_anchor(self):
        return None
