"""A fixed-step spring plant around a :class:`~gateway.control.ControlCore`: no bus, no Zenoh, no clock.

:class:`CorePlant` builds the rig's decoded frames each 20 ms step (RIG_CLOCK,
INTERLOCKS, HOIST_STATUS, TOPDRIVE_STATUS, LOADCELL), feeds them to the core, and applies the
HOIST_CMD the core returns to a block on a drill string of stiffness ``stiffness_kg_m`` above a
rock at ``rock_top_m`` (hoist velocity lag ``hoist_tau_s``, seeded Gaussian load-cell noise).
Commands go in as real payloads through :meth:`command`. Used by the safety tests that need a
plant but not the whole simulated rig.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from gateway.commands import CommandKind, Verdict
from gateway.config import GatewayConfig
from gateway.contract.codec import DecodedFrame, RigCodec
from gateway.contract.payloads import EstopCommand, HoistCommand, HoistMode, ResetCommand, TopdriveCommand
from gateway.control import ControlCore, CycleResult

CODEC = RigCodec()
STEP_S = 0.02
#: Frames of one step in the simulated rig's order.
STEP_FRAMES = ("RIG_CLOCK", "INTERLOCKS", "HOIST_STATUS", "TOPDRIVE_STATUS", "LOADCELL")
FRAME_IDS = {name: CODEC.frame_id(name) for name in STEP_FRAMES}


class CorePlant:
    """The control core on a one-axis spring plant, stepped by hand."""

    def __init__(self, cfg: GatewayConfig | None = None, *, frame_kg: float = 30.0, rock_top_m: float = 0.85,
                 block_pos_m: float = 0.8, stiffness_kg_m: float = 2.0e4, hoist_tau_s: float = 0.05,
                 noise_kg: float = 3.0, seed: int = 0) -> None:
        self.core = ControlCore(cfg or GatewayConfig())
        self.frame_kg, self.rock_top_m, self.pos_m = frame_kg, rock_top_m, block_pos_m
        self.stiffness_kg_m, self.hoist_tau_s, self.noise_kg = stiffness_kg_m, hoist_tau_s, noise_kg
        self.rng = np.random.default_rng(seed)
        self.t_s = 0.0
        self.mono_s = 1000.0  # the gateway's monotonic clock: runs with rig time (speed 1) unless a test moves it
        self.vel_m_s = 0.0
        self.cmd_vel_m_s = 0.0
        self.hoist_enable = True
        self.estop = False
        self.overload = False
        self.silent: set[str] = set()  # frame names not sent (a dead node)
        self.seq: dict[CommandKind, int] = {}
        self._counter: dict[str, int] = {}
        self.results: list[CycleResult] = []

    @property
    def true_wob_kg(self) -> float:
        return max(0.0, self.pos_m - self.rock_top_m) * self.stiffness_kg_m

    @property
    def state(self) -> str:
        return str(self.core.decision.state)

    def frames(self) -> dict[str, dict[str, float]]:
        hookload = self.true_wob_kg + self.frame_kg + self.noise_kg * float(self.rng.standard_normal())
        return {
            "RIG_CLOCK": {"time": round(self.t_s, 3), "speed": 1.0},
            "INTERLOCKS": {"upper_limit": 0, "lower_limit": 0, "estop": int(self.estop), "target_depth": 0},
            "HOIST_STATUS": {"position": self.pos_m, "velocity": self.vel_m_s, "state": 1, "fault": 0},
            "TOPDRIVE_STATUS": {"rpm": 0.0, "torque": 0.0, "state": 1, "fault": 0},
            "LOADCELL": {"hookload": hookload, "overload": int(self.overload)},
        }

    def feed(self, names: Iterable[str]) -> list[CycleResult]:
        """Encode, decode and ingest this step's frames ``names`` (in that order)."""
        values = self.frames()
        out: list[CycleResult] = []
        for name in names:
            if name in self.silent:
                continue
            counter = self._counter[name] = (self._counter.get(name, -1) + 1) % 256
            # Decoded frames built directly (the codec has its own tests): keeps a step ~0.1 ms.
            frame = DecodedFrame(name, FRAME_IDS[name], {k: float(v) for k, v in values[name].items()}, counter)
            out.extend(self.core.ingest(frame, self.mono_s))
        return out

    def step(self, n: int = 1) -> None:
        """``n`` rig steps: frames in, the cycle's HOIST_CMD applied to the plant, physics."""
        for _ in range(n):
            self.t_s += STEP_S
            self.mono_s += STEP_S
            for commands, _meas in self.feed(STEP_FRAMES):
                if commands.hoist is not None:
                    self.cmd_vel_m_s = float(commands.hoist["velocity_setpoint"])
                    self.hoist_enable = bool(commands.hoist["enable"])
            target = self.cmd_vel_m_s if self.hoist_enable else 0.0
            if not self.hoist_enable:
                self.vel_m_s = 0.0  # quick stop
            self.vel_m_s += (target - self.vel_m_s) * STEP_S / (self.hoist_tau_s + STEP_S)
            self.pos_m += self.vel_m_s * STEP_S

    def command(self, kind: CommandKind, **fields: object) -> Verdict:
        """Send one command payload stamped with the current rig time and the next ``seq``."""
        seq = self.seq[kind] = self.seq.get(kind, 0) + 1
        t = float(fields.pop("t", self.core.rig_time_s or 0.0))  # type: ignore[arg-type]
        if kind is CommandKind.HOIST:
            mode = fields.pop("mode", HoistMode.HOLD)
            payload = HoistCommand(mode, seq, t, **fields).to_payload()  # type: ignore[arg-type]
        elif kind is CommandKind.TOPDRIVE:
            payload = TopdriveCommand(float(fields.pop("rpm", 0.0)), seq, t).to_payload()  # type: ignore[arg-type]
        elif kind is CommandKind.ESTOP:
            payload = EstopCommand(bool(fields.pop("active", True)), seq, t).to_payload()
        else:
            payload = ResetCommand(seq, t).to_payload()
        verdict = self.core.on_command(kind, payload, self.mono_s)
        commands = self.core.drive_commands(0.0)  # sent at once, as the bridge does
        if verdict.accepted and commands.hoist is not None and kind is not CommandKind.TOPDRIVE:
            self.cmd_vel_m_s = float(commands.hoist["velocity_setpoint"])
            self.hoist_enable = bool(commands.hoist["enable"])
        return verdict

    def velocity(self, v_m_s: float) -> Verdict:
        return self.command(CommandKind.HOIST, mode=HoistMode.VELOCITY, velocity_m_s=v_m_s)

    def hold(self) -> Verdict:
        return self.command(CommandKind.HOIST, mode=HoistMode.HOLD)
