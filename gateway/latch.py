"""The e-stop latch on disk: an e-stop survives a gateway restart until an explicit reset.

:class:`EstopLatchFile` writes a small JSON file (atomically: temp file + rename) when the
gateway enters ESTOP and removes it when a reset leaves ESTOP. A gateway that starts and finds
the file starts in ESTOP (reason ``estop:persisted``) and waits for ``cmd/reset`` like any e-stop.
Default path: ``$STATE_DIRECTORY/gateway-<rig_id>.estop`` when systemd provides
``STATE_DIRECTORY`` (``StateDirectory=`` in the unit), else only with ``--latch-file``.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

from gateway.contract.errors import ConfigError

logger = logging.getLogger(__name__)


def default_latch_path(rig_id: str) -> Path | None:
    """The latch file systemd's ``StateDirectory=`` implies, or None outside systemd."""
    state_dir = os.environ.get("STATE_DIRECTORY", "").split(":")[0]
    return Path(state_dir) / f"gateway-{rig_id}.estop" if state_dir else None


class EstopLatchFile:
    """Mirrors the ESTOP state to a file; :meth:`latched_at_start` reads it once."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.persisted = self.path.exists()
        if not self.path.parent.is_dir():
            raise ConfigError(f"directory of the e-stop latch file {self.path} does not exist")

    def latched_at_start(self) -> list[str]:
        """Reasons of an e-stop latched by a previous gateway run (empty if none)."""
        if not self.persisted:
            return []
        try:
            data = json.loads(self.path.read_text())
            reasons = [str(r) for r in data.get("reasons", [])]
        except (OSError, ValueError, AttributeError) as e:  # unreadable: latched all the same
            logger.error("e-stop latch file %s unreadable (%s): staying in ESTOP", self.path, e)
            reasons = []
        return reasons

    def sync(self, estop: bool, reasons: tuple[str, ...] | list[str]) -> None:
        """Write the file on entering ESTOP, remove it on leaving; no-op otherwise."""
        if estop and not self.persisted:
            tmp = self.path.with_suffix(self.path.suffix + ".tmp")
            tmp.write_text(json.dumps({"reasons": list(reasons), "wall_t": time.time()}))
            os.replace(tmp, self.path)
            self.persisted = True
            logger.warning("e-stop latch persisted to %s", self.path)
        elif not estop and self.persisted:
            self.path.unlink(missing_ok=True)
            self.persisted = False
            logger.warning("e-stop latch file %s removed (reset)", self.path)
