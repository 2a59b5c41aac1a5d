"""The fmpy master and everything around it: recordings, splines, inverse dynamics, replication,
reports, studies and the `somersault` command line. May import somersault_physics (fmu/)."""

__version__ = "0.1.0"
