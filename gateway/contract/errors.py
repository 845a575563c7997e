"""Exception tree shared by gateway, controller and simrig (the contract's errors).

    RigbusError
     +-- FrameError (ValueError)          a CAN frame that must not be acted on
     |    +-- UnknownFrameError           arbitration id not in rig.dbc
     |    +-- FrameLengthError            DLC differs from the DBC length
     |    +-- CrcError                    CRC-8 SAE J1850 mismatch
     |    +-- CounterError                rolling counter repeated or skipped
     |    +-- SignalRangeError            a decoded value outside the DBC [min|max]
     +-- PayloadError (ValueError)        a Zenoh payload that must not be acted on
     |    +-- CommandRejected             well-formed, but stale / out of order / out of range
     |    +-- MeasurementError            a measurement sample that cannot be used (NaN/inf)
     +-- ConfigError (ValueError)         a bad rig or Zenoh configuration
     +-- LinkError (ConnectionError)      the CAN link is down
     +-- DriveError                       a CiA 402 drive failed to boot / an SDO timed out or aborted
"""

from __future__ import annotations


class RigbusError(Exception):
    """Base of every error raised by rigbus on purpose."""


class FrameError(RigbusError, ValueError):
    """A CAN frame that fails the strict codec; it is counted and dropped."""


class UnknownFrameError(FrameError):
    """The frame's arbitration id is not defined in the rig's DBC."""


class FrameLengthError(FrameError):
    """The frame's DLC differs from the length the DBC defines."""


class CrcError(FrameError):
    """The frame's CRC-8 (last byte) does not match its contents."""


class CounterError(FrameError):
    """The frame's rolling counter repeated or jumped (stale, replayed or lost frames)."""


class SignalRangeError(FrameError):
    """A signal value lies outside the [min|max] range of the DBC."""


class PayloadError(RigbusError, ValueError):
    """A Zenoh payload that is not valid msgpack or does not follow the contract."""


class CommandRejected(PayloadError):  # noqa: N818 - a rejection, named for what happened
    """A well-formed command that must not be acted on (stale, out of order, out of range)."""


class MeasurementError(PayloadError):
    """A measurement (e.g. a seeker ``Sample``) with a non-finite or impossible value."""


class ConfigError(RigbusError, ValueError):
    """A rig, controller or Zenoh configuration that cannot be used."""


class LinkError(RigbusError, ConnectionError):
    """The CAN link is lost (server gone, interface down, send failed)."""


class DriveError(RigbusError):
    """A CiA 402 drive did not boot or answer: names the axis, the node and the object index."""

    def __init__(self, message: str, index: int | None = None) -> None:
        super().__init__(message)
        self.index = index
