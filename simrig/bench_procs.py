"""The bench's child processes: start in order, watch, show progress, stop (SIGTERM then SIGKILL).

Every wait is bounded (``*_TIMEOUT_S``, wall seconds). Children run in their own session so a
Ctrl-C in the terminal reaches only the bench, which then stops them in order: controller first
(it finishes its program: pull off, stop rotation), then recorder, gateway and simrig.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import signal
import socket
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import zenoh

from gateway.contract.cli_options import make_config
from gateway.contract.errors import ConfigError, PayloadError
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import telemetry
from gateway.contract.units import CM_MIN_PER_M_H

logger = logging.getLogger(__name__)

#: Stop order (reverse of start order).
STOP_ORDER = ("controller", "web", "recorder", "gateway", "simrig")
#: Children whose exit is not a run fault (the dashboard is for people watching, not the run).
OPTIONAL = ("web",)


@dataclass
class Child:
    name: str
    popen: subprocess.Popen[bytes]
    log: Any
    stopped_by_us: bool = False


class ProcessSet:
    """The bench's processes and its own Zenoh session (progress line only)."""

    #: Wall time allowed for each process to come up, s.
    STARTUP_TIMEOUT_S = 30.0
    #: Wall time for the controller to finish (pull off, stop rotation) after SIGTERM, s.
    STOP_GRACE_S = 30.0
    #: Wall time between SIGTERM and SIGKILL for the other processes, s.
    TERM_TIMEOUT_S = 5.0
    #: Progress line period, s (wall).
    PROGRESS_PERIOD_S = 0.5
    #: Wall-time slack on top of duration/speed before the bench gives up, s.
    WALL_SLACK_S = 120.0
    #: Poll period while waiting for a process to come up, s.
    POLL_S = 0.05
    #: After the controller died on its own, the rest keep running this long, s (wall): the
    #: recording then shows the gateway's reaction (its watchdog, in rig time).
    AFTER_CRASH_S = 3.0
    #: Telemetry tools (export, plot) must finish within this, s.
    TOOL_TIMEOUT_S = 900.0  # a long run's MCAP export takes minutes on a loaded machine

    def __init__(self, run_dir: Path, keys: RigKeys, endpoint: str, out: TextIO) -> None:
        self.run_dir = run_dir
        self.keys = keys
        self.endpoint = endpoint
        self.out = out
        self.children: dict[str, Child] = {}
        self._lock = threading.Lock()
        self._ctl: dict[str, Any] = {}
        #: Wall time from the controller's start to the end of the watch, s.
        self.wall_s = 0.0
        #: Wall time the others keep running (and recording) after the controller died, s.
        self.after_crash_s = self.AFTER_CRASH_S

    # --- starting ---------------------------------------------------------------------------
    def start(self, name: str, cmd: list[str]) -> Child:
        log = open(self.run_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed in stop_all
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        popen = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 start_new_session=True, env=env)
        child = Child(name, popen, log)
        self.children[name] = child
        logger.info("started %s (pid %d): %s", name, popen.pid, " ".join(cmd))
        return child

    def _wait_for(self, what: str, ready: Any, child: Child) -> None:
        deadline = time.monotonic() + self.STARTUP_TIMEOUT_S
        for _ in range(int(self.STARTUP_TIMEOUT_S / self.POLL_S) + 1):
            if time.monotonic() >= deadline:
                break
            if child.popen.poll() is not None:
                raise ConfigError(f"{child.name} exited with {child.popen.returncode} while starting "
                                  f"(see {self.run_dir / (child.name + '.log')})")
            if ready():
                return
            time.sleep(self.POLL_S)
        raise ConfigError(f"{what} not ready after {self.STARTUP_TIMEOUT_S:g} s")

    def run(self, cmds: dict[str, list[str]], can_port: int | None, duration_s: float, speed: float,
            stop: threading.Event, rig_bound: bool = True) -> list[str]:
        """Start everything, watch until done / duration / stop; return process faults.

        ``rig_bound``: the bench asks the controller to finish at ``duration_s`` of rig time (False:
        the controller bounds itself, as in lock-step); ``speed`` sizes the wall-time bound.
        """
        port = int(self.endpoint.rsplit(":", 1)[1])
        if _port_open(port):
            raise ConfigError(f"Zenoh endpoint {self.endpoint} is already in use (another bench or router?); "
                              "pass --endpoint tcp/127.0.0.1:<free port>")
        sim = self.start("simrig", cmds["simrig"])
        sim_log = self.run_dir / "simrig.log"
        if can_port is not None:
            # The simrig prints the server URL once it is listening (a raw probe would upset it).
            self._wait_for(f"CAN server on 127.0.0.1:{can_port}",
                           lambda: b"python-can-remote server at" in sim_log.read_bytes(), sim)
        else:
            time.sleep(0.5)
        gw = self.start("gateway", cmds["gateway"])
        self._wait_for(f"gateway on {self.endpoint}", lambda: _port_open(port), gw)
        conf = make_config(connect=[self.endpoint])
        with zenoh.open(conf) as session:
            alive = threading.Event()
            subs = [
                # state/controller carries the last measurement too: the bench need not take
                # every meas sample (500/s at 10x) just for a progress line.
                session.declare_subscriber(self.keys.state_controller, self._on_ctl),
                session.liveliness().declare_subscriber(self.keys.alive_gateway, lambda s: alive.set(),
                                                        history=True),
            ]
            try:
                self._wait_for("gateway liveliness token", alive.is_set, gw)
                rec = self.start("recorder", cmds["recorder"])
                log_path = self.run_dir / "recorder.log"
                self._wait_for("recorder", lambda: b"recording rig/" in log_path.read_bytes(), rec)
                if "web" in cmds:
                    self._start_web(cmds["web"])
                # The operator tool starts alongside the controller (it waits for its state): a
                # Python start-up on a loaded machine takes seconds of rig time at 10x.
                operator = self._start_operator(cmds["program"]) if "program" in cmds else None
                ctl = self.start("controller", cmds["controller"])
                if operator is not None:
                    self._wait_operator(operator, ctl)
                t0 = time.monotonic()
                try:
                    return self._watch(duration_s, speed, stop, rig_bound)
                finally:
                    self.wall_s = time.monotonic() - t0
            finally:
                for sub in subs:
                    sub.undeclare()

    def _start_web(self, cmd: list[str]) -> None:
        """Start the dashboard and print its URL; if it cannot start (port in use, no aiohttp) say
        so and go on without it."""
        web = self.start("web", cmd)
        log_path = self.run_dir / "web.log"
        try:
            self._wait_for("dashboard", lambda: b"dashboard of" in log_path.read_bytes(), web)
        except ConfigError:
            error = [line for line in log_path.read_text(errors="replace").splitlines() if line.startswith("error:")]
            self.out.write(f"bench: no dashboard ({error[-1] if error else 'see web.log'})\n")
            self._signal(web, signal.SIGTERM)
            return
        line = next(x for x in log_path.read_text(errors="replace").splitlines() if "dashboard of" in x)
        self.out.write(f"bench: live dashboard at {line.rpartition(' at ')[2]}\n")
        self.out.flush()

    def _start_operator(self, cmd: list[str]) -> subprocess.Popen[bytes]:
        """Start the program as an operator does: ``controller program start`` (cmd/program)."""
        with open(self.run_dir / "program.log", "wb") as log:
            return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    start_new_session=True)

    def _wait_operator(self, proc: subprocess.Popen[bytes], ctl: Child) -> None:
        """The operator tool's result (bounded: its own ``--timeout`` plus start-up slack)."""
        log_path = self.run_dir / "program.log"
        try:
            status = proc.wait(timeout=2 * self.STARTUP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            status = proc.wait(timeout=self.TERM_TIMEOUT_S)
        if status != 0:
            why = f"exited with {ctl.popen.returncode}" if ctl.popen.poll() is not None else "is running"
            raise ConfigError(f"the operator start failed with status {status} (see {log_path}; the controller {why})")
        logger.info("program started: %s", log_path.read_text().strip())

    # --- watching ---------------------------------------------------------------------------
    def _on_ctl(self, sample: zenoh.Sample) -> None:
        try:
            obj = telemetry(sample.payload.to_bytes())
        except PayloadError:
            return
        with self._lock:
            self._ctl = obj

    def _watch(self, duration_s: float, speed: float, stop: threading.Event, rig_bound: bool) -> list[str]:
        faults: list[str] = []
        wall_deadline = time.monotonic() + duration_s / speed + self.WALL_SLACK_S
        t_start: float | None = None
        finishing = False
        finish_deadline = math.inf
        ctl = self.children["controller"]
        # Bounded in count as well as by the wall deadline (each pass waits one progress period).
        passes = int((wall_deadline - time.monotonic() + self.STOP_GRACE_S) / self.PROGRESS_PERIOD_S) + 2
        for _ in range(passes):
            if finishing:
                time.sleep(self.PROGRESS_PERIOD_S)  # stop may be set: waiting on it would not wait
            else:
                stop.wait(self.PROGRESS_PERIOD_S)
            self.progress()
            if ctl.popen.poll() is not None:
                if ctl.popen.returncode != 0 and not ctl.stopped_by_us:
                    time.sleep(self.after_crash_s)  # record how the gateway reacts (rig time runs on)
                return faults
            for name, child in self.children.items():
                if name != "controller" and name not in OPTIONAL and child.popen.poll() is not None:
                    faults.append(f"{name} exited unexpectedly with {child.popen.returncode}")
                    return faults
            now = time.monotonic()
            with self._lock:
                t, phase = self._ctl.get("t"), self._ctl.get("phase")
            # The rig-time bound counts from the operator's start, not from the wait before it.
            if isinstance(t, (int, float)) and t_start is None and phase != "wait_start":
                t_start = float(t)
            over = rig_bound and t_start is not None and isinstance(t, (int, float)) and t - t_start >= duration_s
            if not finishing and (stop.is_set() or over or now > wall_deadline):
                why = "stop requested" if stop.is_set() else ("rig-time bound" if over else "wall-time bound")
                if now > wall_deadline:
                    faults.append("wall-time bound reached before the run ended")
                self.out.write(f"\nbench: {why}: asking the controller to finish\n")
                self._signal(ctl, signal.SIGTERM)
                finishing, finish_deadline = True, now + self.STOP_GRACE_S
            elif finishing and now > finish_deadline:
                faults.append("controller did not finish within the grace time")
                return faults
        faults.append("bench watch loop ran out of passes")
        return faults

    def progress(self) -> None:
        """Write the one-line status (``\\r``, no newline)."""
        with self._lock:
            m = c = dict(self._ctl)

        def f(obj: dict[str, Any], key: str, fmt: str, scale: float = 1.0) -> str:
            v = obj.get(key)
            return format(v * scale, fmt) if isinstance(v, (int, float)) and not isinstance(v, bool) else "-"

        line = (f"t {f(m, 't', '7.1f')} s | depth {f(c, 'depth_m', '6.3f')} m | {str(c.get('phase', '-')):13s} | "
                f"WOB {f(m, 'wob_kg', '5.1f')} kg | WOB0 {f(c, 'wob0_kg', '5.2f')} kg | "
                f"RPM {f(m, 'rpm', '5.0f')} | ROP {f(c, 'rop_m_h', '5.2f', CM_MIN_PER_M_H)} cm/min | "
                f"T {f(m, 'torque_nm', '4.2f')} N.m")
        self.out.write("\r" + line)
        self.out.flush()

    # --- stopping ---------------------------------------------------------------------------
    @staticmethod
    def _signal(child: Child, sig: int) -> None:
        if child.popen.poll() is None:
            child.stopped_by_us = True
            with contextlib.suppress(ProcessLookupError):
                child.popen.send_signal(sig)

    def stop_all(self) -> None:
        """Stop the children in :data:`STOP_ORDER` (bounded), close their logs."""
        for name in STOP_ORDER:
            child = self.children.get(name)
            if child is None:
                continue
            timeout = self.STOP_GRACE_S if name == "controller" else self.TERM_TIMEOUT_S
            self._signal(child, signal.SIGTERM)
            try:
                child.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                logger.warning("%s did not stop in %.0f s: killing it", name, timeout)
                child.popen.kill()
                child.popen.wait(timeout=self.TERM_TIMEOUT_S)
            child.log.close()

    def exit_codes(self) -> dict[str, int | None]:
        return {name: c.popen.returncode for name, c in self.children.items()}

    def exit_faults(self) -> list[str]:
        """Bad exits: the controller not DONE (non-zero), or a tool failing on its own."""
        faults = []
        ctl = self.children.get("controller")
        if ctl is not None and ctl.popen.returncode not in (0, None):
            faults.append(f"controller exited with {ctl.popen.returncode} (program not done; see controller.log)")
        rec = self.children.get("recorder")
        if rec is not None and rec.popen.returncode not in (0, None, -signal.SIGTERM):
            faults.append(f"recorder exited with {rec.popen.returncode} (see recorder.log)")
        return faults

    @classmethod
    def run_tool(cls, cmd: list[str], log_path: Path) -> int:
        """Run a short tool to completion (bounded), output to ``log_path``."""
        with open(log_path, "wb") as log:
            try:
                return subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      timeout=cls.TOOL_TIMEOUT_S, check=False).returncode
            except subprocess.TimeoutExpired:
                return -1


def _port_open(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0
