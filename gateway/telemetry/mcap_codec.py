"""How a :class:`~gateway.telemetry.recording.Record` maps onto MCAP channels and messages (pure).

One channel per Zenoh key, topic = the key (``rig/sim0/meas``, ``rig/sim0/state/gateway``, ...),
``message_encoding="json"``, schema encoding ``jsonschema`` (:mod:`~gateway.telemetry.schemas`).
A sample's msgpack map is stored as the equivalent JSON object, so a plotting tool sees every
field; re-packing that JSON gives back the original msgpack bytes for any contract payload
(string keys, finite floats, ints, bools, strings, nested maps/lists; key order is kept).

Times: ``log_time`` is the recorder's receive time (UNIX ns), ``publish_time`` the payload's rig
time ``t`` in ns (receive time when there is none), ``sequence`` the payload's ``seq`` mod 2**32.

Events have their own channels (``metadata["rigbus.kind"]`` says which; the reader relies on it):

================  ==============================  =========================================
kind              topic                           message
================  ==============================  =========================================
``put``           the key                         the payload as JSON
``reply``         ``rig/<id>/config/gateway``     the reply payload as JSON
``alive``/``dead``  the token key (``.../alive/gateway``)  ``{"alive": true|false}``
``raw``           ``_rigbus/raw``                 ``{"key", "payload_b64", "encoding"}``: a PUT
                                                  whose payload is not a JSON-able msgpack map
``delete``        ``_rigbus/delete``              ``{"key"}``
``miss``          ``_rigbus/miss``                ``{"nb", "source"}`` (zenoh-ext Miss)
================  ==============================  =========================================

File metadata records: ``rigbus.recording`` (rig_id, created_wall_s, contract, format, meta as
JSON) written first, ``rigbus.summary`` (the recorder's final statistics as JSON) written on a
clean stop, which the reader returns as the ``END`` record.
"""

from __future__ import annotations

import base64
import json
import math
from dataclasses import dataclass
from typing import Any

import msgpack

from gateway.contract.payloads import ENCODING, MAX_TELEMETRY_BYTES
from gateway.telemetry.recording import Record, RecordingError, RecordingHeader, RecordKind

KIND_KEY = "rigbus.kind"
RAW_TOPIC = "_rigbus/raw"
DELETE_TOPIC = "_rigbus/delete"
MISS_TOPIC = "_rigbus/miss"
HEADER_METADATA = "rigbus.recording"
SUMMARY_METADATA = "rigbus.summary"
FORMAT_NAME = "rigbus-mcap"
FORMAT_VERSION = "1"
MCAP_MAGIC = b"\x89MCAP0\r\n"
_SEQ_MOD = 1 << 32


@dataclass(frozen=True, slots=True)
class McapMessage:
    """What to write for one record: channel (topic, kind), schema name, JSON body, times."""

    topic: str
    kind: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int = 0


def _json_bytes(obj: Any) -> bytes:
    # check_circular off: a msgpack map cannot be circular, and the check costs per sample.
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, check_circular=False).encode()


def json_map(payload: bytes) -> tuple[dict[str, Any], bytes] | None:
    """The msgpack map in ``payload`` and its JSON, if it is a map with string keys that JSON can
    hold (no bytes, NaN, inf or ext types), else None. One decode and one encode per sample."""
    if len(payload) > MAX_TELEMETRY_BYTES:
        return None
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=True)
        if not isinstance(obj, dict):
            return None
        return obj, _json_bytes(obj)
    except (ValueError, TypeError, RecursionError):
        return None


def _ns(seconds: float) -> int:
    return max(0, int(round(seconds * 1e9)))


def to_message(record: Record) -> McapMessage:
    """The MCAP message of a record (END is not a message: see :data:`SUMMARY_METADATA`)."""
    log_ns = _ns(record.recv_wall_s)
    kind = record.kind
    if kind in (RecordKind.PUT, RecordKind.REPLY):
        decoded = json_map(record.payload)
        if decoded is None:
            body = {"key": record.key, "payload_b64": base64.b64encode(record.payload).decode(),
                    "encoding": record.encoding}
            return McapMessage(RAW_TOPIC, "raw", _json_bytes(body), log_ns, log_ns)
        obj, data = decoded
        t, seq = obj.get("t"), obj.get("seq")
        rig_ns = (_ns(t) if isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t) and t >= 0
                  else log_ns)
        sequence = seq % _SEQ_MOD if isinstance(seq, int) and not isinstance(seq, bool) and seq >= 0 else 0
        return McapMessage(record.key, kind.value, data, log_ns, rig_ns, sequence)
    if kind in (RecordKind.ALIVE, RecordKind.DEAD):
        return McapMessage(record.key, "alive", _json_bytes({"alive": kind is RecordKind.ALIVE}), log_ns, log_ns)
    if kind is RecordKind.DELETE:
        return McapMessage(DELETE_TOPIC, "delete", _json_bytes({"key": record.key}), log_ns, log_ns)
    if kind is RecordKind.MISS:
        miss = msgpack.unpackb(record.payload, raw=False) if record.payload else {}
        return McapMessage(MISS_TOPIC, "miss", _json_bytes({"nb": int(miss.get("nb", 0)),
                                                             "source": str(miss.get("source", record.source))}),
                           log_ns, log_ns)
    raise RecordingError(f"{kind.value} records are not MCAP messages")


def from_message(topic: str, kind: str, data: bytes, log_time_ns: int, root: str) -> Record:
    """The record a message stands for (the inverse of :func:`to_message`)."""
    recv_s = log_time_ns / 1e9
    try:
        obj = json.loads(data)
    except ValueError as e:
        raise RecordingError(f"{topic}: message is not JSON: {e}") from e
    if not isinstance(obj, dict):
        raise RecordingError(f"{topic}: message is not a JSON object")
    if kind in ("put", "reply"):
        return Record(topic, RecordKind(kind), recv_s, msgpack.packb(obj, use_bin_type=True), encoding=ENCODING)
    if kind == "alive":
        return Record(topic, RecordKind.ALIVE if obj.get("alive") else RecordKind.DEAD, recv_s)
    if kind == "raw":
        return Record(str(obj.get("key", "")), RecordKind.PUT, recv_s, base64.b64decode(obj.get("payload_b64", "")),
                      encoding=obj.get("encoding"))
    if kind == "delete":
        return Record(str(obj.get("key", "")), RecordKind.DELETE, recv_s)
    if kind == "miss":
        source = obj.get("source")
        return Record(root, RecordKind.MISS, recv_s, msgpack.packb({"nb": obj.get("nb", 0), "source": source}),
                      source=source)
    raise RecordingError(f"{topic}: unknown channel kind {kind!r}")


def header_metadata(header: RecordingHeader) -> dict[str, str]:
    return {"format": FORMAT_NAME, "version": FORMAT_VERSION, "rig_id": header.rig_id,
            "created_wall_s": repr(header.created_wall_s), "contract": header.contract,
            "meta": json.dumps(header.meta, default=str)}


def header_from_metadata(data: dict[str, str]) -> RecordingHeader:
    if data.get("format") != FORMAT_NAME:
        raise RecordingError(f"MCAP metadata {HEADER_METADATA!r} is not of format {FORMAT_NAME!r}")
    try:
        meta = json.loads(data.get("meta") or "{}")
        return RecordingHeader(rig_id=data.get("rig_id", ""), created_wall_s=float(data.get("created_wall_s", 0)),
                               contract=data.get("contract", ""), meta=meta if isinstance(meta, dict) else {})
    except ValueError as e:
        raise RecordingError(f"bad {HEADER_METADATA} metadata: {e}") from e


def summary_metadata(record: Record) -> dict[str, str]:
    summary = msgpack.unpackb(record.payload, raw=False) if record.payload else {}
    return {"json": json.dumps(summary, default=str)}


def summary_record(data: dict[str, str], root: str, recv_wall_s: float) -> Record:
    try:
        summary = json.loads(data.get("json") or "{}")
    except ValueError:
        summary = {}
    return Record(root, RecordKind.END, recv_wall_s, msgpack.packb(summary, use_bin_type=True))
