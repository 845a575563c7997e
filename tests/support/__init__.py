"""Shared test support: loopback ports (:mod:`.ports`), subprocesses (:mod:`.procs`), namespaces (:mod:`.topology`)."""
