"""Replay a recording on Zenoh with its original timing (scaled): ``telemetry replay FILE``.

Every recorded sample of ``meas``, ``state/*`` (and any other telemetry key) is put again on the
same key (or on ``rig/<--rig-id>/...``) with the contract encoding, at its recorded receive time
scaled by ``1/speed``; liveliness tokens are declared and undeclared when the recording saw them
appear and go, and the last recorded ``config/gateway`` reply is served to queries. So the monitor,
the dashboard and users' own scripts see a past run as they saw it live.

Never replayed: ``cmd/*`` (commands are the rig's inputs: republishing them could move a real
rig listening on that id) and ``tare``. Payloads go out byte for byte as recorded (an MCAP
recording re-packs its JSON into the publisher's exact msgpack).

:class:`ReplayClock` is the pure timing (recording time -> due wall time); :class:`Replayer` the
thin Zenoh loop.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from gateway.contract.errors import ConfigError
from gateway.contract.keys import RigKeys, parse_key
from gateway.contract.payloads import ENCODING
from gateway.telemetry.reader import open_reader
from gateway.telemetry.recording import Record, RecordKind

logger = logging.getLogger(__name__)

#: Key suffixes never republished (see the module docstring).
NEVER_REPLAYED = ("cmd/", "tare")


@dataclass(slots=True)
class ReplayClock:
    """Maps a record's receive time to the wall time it is due (pure: callers pass the times).

    ``speed`` 0 means "as fast as possible": everything is due at once.
    """

    speed: float = 1.0
    first_record_s: float | None = None
    start_wall_s: float = 0.0

    def due_s(self, record_s: float, now_s: float) -> float:
        if self.first_record_s is None:
            self.first_record_s, self.start_wall_s = record_s, now_s
        if self.speed <= 0:
            return now_s
        # Out-of-order receive times (a reply, a history sample) are due at once, never earlier.
        return self.start_wall_s + max(0.0, record_s - self.first_record_s) / self.speed


@dataclass(slots=True)
class ReplayStats:
    """What a replay has done so far."""

    published: int = 0
    skipped: int = 0  # cmd/*, tare, other rigs' keys, records without a key
    tokens: int = 0
    passes: int = 0
    replayed_s: float = 0.0  # recording time replayed in the current pass, s
    total_s: float = 0.0  # recording time of one pass, s
    per_key: dict[str, int] = field(default_factory=dict)


def scan_span(path: str | os.PathLike[str]) -> tuple[float, float, int]:
    """(first receive time, last receive time, records) of a recording."""
    first = last = None
    n = 0
    for record in open_reader(path):
        if record.kind is RecordKind.END:
            continue
        first = record.recv_wall_s if first is None else min(first, record.recv_wall_s)
        last = record.recv_wall_s if last is None else max(last, record.recv_wall_s)
        n += 1
    if first is None or last is None:
        raise ConfigError(f"{path} holds no records to replay")
    return first, last, n


class Replayer:
    """Republish one recording on ``session``; ``run`` returns when it is done or ``stop`` is set."""

    def __init__(self, session: zenoh.Session, path: str | os.PathLike[str], *, speed: float = 1.0,
                 rig_id: str | None = None, loop: bool = False,
                 progress: Callable[[ReplayStats], None] | None = None, progress_period_s: float = 1.0,
                 wait_subscriber_s: float = 0.0) -> None:
        if speed < 0:
            raise ConfigError(f"--speed must be >= 0, got {speed}")
        self.session = session
        self.path = path
        self.speed = speed
        self.keys = RigKeys(rig_id) if rig_id else None
        self.loop = loop
        self.progress = progress
        self.progress_period_s = progress_period_s
        self.wait_subscriber_s = wait_subscriber_s
        self.stats = ReplayStats()
        self._publishers: dict[str, Any] = {}
        self._tokens: dict[str, Any] = {}
        self._config: bytes | None = None
        self._config_key: str | None = None
        self._queryable: Any = None

    def target_key(self, key: str) -> str | None:
        """The key a recorded key is republished on, or None if it is not replayed."""
        try:
            rig_id, suffix = parse_key(key)
        except ConfigError:
            return None
        if suffix.startswith(NEVER_REPLAYED):
            return None
        return (self.keys or RigKeys(rig_id)).root + "/" + suffix

    def _publisher(self, key: str) -> Any:
        pub = self._publishers.get(key)
        if pub is None:
            # BLOCK: on a loaded machine a replay must not drop what the recording has.
            pub = self._publishers[key] = self.session.declare_publisher(
                key, encoding=ENCODING, congestion_control=zenoh.CongestionControl.BLOCK)
        return pub

    def _on_query(self, query: zenoh.Query) -> None:
        if self._config is not None and self._config_key is not None:
            query.reply(self._config_key, self._config, encoding=ENCODING)

    def _emit(self, record: Record) -> None:
        key = self.target_key(record.key)
        if key is None:
            self.stats.skipped += 1
            return
        if record.kind is RecordKind.PUT:
            self._publisher(key).put(record.payload)
            self.stats.published += 1
            self.stats.per_key[key] = self.stats.per_key.get(key, 0) + 1
        elif record.kind is RecordKind.ALIVE and key not in self._tokens:
            self._tokens[key] = self.session.liveliness().declare_token(key)
            self.stats.tokens += 1
        elif record.kind is RecordKind.DEAD and key in self._tokens:
            self._tokens.pop(key).undeclare()
        elif record.kind is RecordKind.REPLY:
            self._config, self._config_key = record.payload, key
            if self._queryable is None:
                self._queryable = self.session.declare_queryable(key, self._on_query)
        else:
            self.stats.skipped += 1

    def run(self, stop: threading.Event | None = None) -> ReplayStats:
        stop = stop or threading.Event()
        first, last, _ = scan_span(self.path)
        self.stats.total_s = last - first
        try:
            if self.wait_subscriber_s > 0:
                self._wait_for_subscriber(stop)
            while not stop.is_set():
                self._one_pass(stop)
                self.stats.passes += 1
                if not self.loop:
                    break
                for token in self._tokens.values():
                    token.undeclare()  # a new pass starts as the recording did: tokens appear again
                self._tokens.clear()
        finally:
            self.close()
        return self.stats

    def _wait_for_subscriber(self, stop: threading.Event) -> None:
        """Declare the publishers first and wait (bounded) until one of them has a subscriber."""
        for record in open_reader(self.path):
            key = self.target_key(record.key) if record.kind is RecordKind.PUT else None
            if key is not None:
                self._publisher(key)
        deadline = time.monotonic() + self.wait_subscriber_s
        while not stop.is_set() and time.monotonic() < deadline:
            if any(p.matching_status.matching for p in self._publishers.values()):
                return
            stop.wait(0.02)
        logger.warning("no subscriber after %.1f s: replaying anyway", self.wait_subscriber_s)

    def _one_pass(self, stop: threading.Event) -> None:
        clock = ReplayClock(self.speed)
        next_progress = time.monotonic()
        for record in open_reader(self.path):
            if record.kind is RecordKind.END:
                continue
            due = clock.due_s(record.recv_wall_s, time.monotonic())
            while not stop.is_set():
                now = time.monotonic()
                if self.progress is not None and now >= next_progress:
                    self.progress(self.stats)
                    next_progress = now + self.progress_period_s
                if now >= due:
                    break
                stop.wait(min(due - now, self.progress_period_s))
            if stop.is_set():
                return
            self.stats.replayed_s = record.recv_wall_s - (clock.first_record_s or record.recv_wall_s)
            self._emit(record)
        if self.progress is not None:
            self.progress(self.stats)

    def close(self) -> None:
        for entity in [*self._tokens.values(), *self._publishers.values(),
                       *([self._queryable] if self._queryable is not None else [])]:
            try:
                entity.undeclare()
            except zenoh.ZError as e:
                logger.warning("undeclaring %s failed: %s", entity, e)
        self._tokens.clear()
        self._publishers.clear()
        self._queryable = None
