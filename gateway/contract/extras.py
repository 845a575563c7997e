"""Optional parts of rigbus and the one error for a missing one: ``install rigbus[EXTRA]``.

The base install is what a rig's gateway and controller need. The extras (pyproject.toml
``[project.optional-dependencies]``) add the desk and analysis tools:

- ``plot``: matplotlib, for ``telemetry plot`` and the reproduction plots;
- ``desk``: python-can-remote, the loopback CAN transport (``-i remote``, ``simrig run --serve-can``,
  ``simrig bench`` and ``gateway bench`` without kernel CAN);
- ``test``: everything the test suite needs (``make`` installs it with ``plot`` and ``desk``).

Modules that need an extra import it through :func:`import_extra`, so a missing one is a
:class:`MissingExtraError` (one ``error: ...`` line in every CLI), not a traceback.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from gateway.contract.errors import RigbusError

#: Top-level import names each extra provides.
EXTRA_PACKAGES: dict[str, tuple[str, ...]] = {
    "plot": ("matplotlib",),
    "desk": ("can_remote",),
}


class MissingExtraError(RigbusError, ImportError):
    """A feature needs an optional dependency that is not installed."""


def missing_extra_message(package: str, extra: str) -> str:
    return f"{package} is not installed: install rigbus[{extra}] (pip install 'rigbus[{extra}]')"


def import_extra(module: str, extra: str) -> ModuleType:
    """``importlib.import_module(module)``; :class:`MissingExtraError` if ``extra``'s packages are missing."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        missing = (e.name or "").split(".")[0]
        if missing in EXTRA_PACKAGES[extra]:
            raise MissingExtraError(missing_extra_message(missing, extra)) from e
        raise


def extra_installed(extra: str) -> bool:
    """True if every package of ``extra`` imports here (for error paths: it really imports them)."""
    try:
        for name in EXTRA_PACKAGES[extra]:
            importlib.import_module(name)
    except ImportError:
        return False
    return True
