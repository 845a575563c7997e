"""One subprocess of a test: output in a log file, bounded waits, a teardown that always ends it.

The one process harness of the suites (fault, soak, security, network): output goes to a file,
never to a pipe that could fill up and stall the child; :meth:`Proc.wait_log` and
:meth:`Proc.wait_for` wait with a timeout and fail with the log if the process died first;
:meth:`Proc.stop` sends SIGCONT (if paused), the signal (SIGTERM), then SIGKILL after a timeout.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def default_log_dir() -> Path:
    """Where logs go when a test gives no folder (one shared temp folder, unique file names)."""
    path = Path(tempfile.gettempdir()) / "rigbus-test-logs"
    path.mkdir(exist_ok=True)
    return path


class Proc:
    """One subprocess with its output in a log file."""

    def __init__(self, name: str, argv: list[str], log_dir: Path | None = None, split_stdout: bool = False,
                 env: dict[str, str] | None = None) -> None:
        self.name = name
        self.argv = argv
        log_dir = log_dir if log_dir is not None else default_log_dir()
        tag = uuid.uuid4().hex[:6]
        self.log_path = log_dir / f"{name}-{tag}.log"
        #: With ``split_stdout``, stdout goes here (e.g. a JSON result) and only stderr to the log.
        self.stdout_path = log_dir / f"{name}-{tag}.out" if split_stdout else None
        self.env = env
        self.popen: subprocess.Popen[bytes] | None = None
        self.paused = False

    @classmethod
    def spawn(cls, name: str, argv: list[str], log_dir: Path | None = None, **kwargs: object) -> Proc:
        """``Proc(...).start()`` in one call."""
        return cls(name, argv, log_dir, **kwargs).start()  # type: ignore[arg-type]

    def start(self) -> Proc:
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **(self.env or {})}
        with open(self.log_path, "wb") as log:
            out = open(self.stdout_path, "wb") if self.stdout_path else None  # noqa: SIM115 - closed below
            try:
                self.popen = subprocess.Popen(self.argv, cwd=REPO, stdin=subprocess.DEVNULL, stdout=out or log,
                                              stderr=subprocess.STDOUT if out is None else log, env=env)
            finally:
                if out is not None:
                    out.close()
        return self

    # --- state ----------------------------------------------------------------------------------
    @property
    def pid(self) -> int:
        assert self.popen is not None
        return self.popen.pid

    @property
    def alive(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    @property
    def returncode(self) -> int | None:
        return None if self.popen is None else self.popen.poll()

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    @property
    def lines(self) -> list[str]:
        """The log so far, line by line (with line ends)."""
        return self.log().splitlines(keepends=True)

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace") if self.stdout_path else self.log()

    def rss_kb(self) -> int:
        """Resident set size from /proc, kB (0 if gone)."""
        try:
            for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
        except OSError:
            pass
        return 0

    # --- waiting --------------------------------------------------------------------------------
    def wait_log(self, pattern: str, timeout_s: float) -> re.Match[str]:
        """Wait until the log matches regex ``pattern``; fail (with the log) if the process dies first."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = re.search(pattern, self.log())
            if m:
                return m
            if not self.alive:
                m = re.search(pattern, self.log())  # it may have printed it just before exiting
                if m:
                    return m
                break
            time.sleep(0.02)
        raise AssertionError(f"{self.name}: {pattern!r} not in its output within {timeout_s} s:\n{self.log()[-3000:]}")

    def wait_for(self, text: str, timeout_s: float) -> str:
        """Wait for a line containing ``text`` and return that line."""
        m = self.wait_log(f"[^\n]*{re.escape(text)}[^\n]*", timeout_s)
        return m.group(0)

    # --- signals and teardown -------------------------------------------------------------------
    def send(self, sig: int) -> None:
        if self.alive:
            assert self.popen is not None
            self.popen.send_signal(sig)
            self.paused = sig == signal.SIGSTOP or (self.paused and sig != signal.SIGCONT)

    def kill(self) -> None:
        """SIGKILL and reap."""
        if self.popen is None:
            return
        if self.popen.poll() is None:
            self.popen.kill()
        self.popen.wait(10)

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int | None:
        """SIGCONT (if paused), ``sig``, then SIGKILL after ``timeout_s``; returns the exit status."""
        if self.popen is None:
            return None
        if self.popen.poll() is None:
            if self.paused:
                self.popen.send_signal(signal.SIGCONT)
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(10)
        return self.popen.returncode
