"""Shared test support: loopback ports (:mod:`.ports`) and subprocesses (:mod:`.procs`)."""
