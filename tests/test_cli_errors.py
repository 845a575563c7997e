"""Bad invocations of every rigbus tool, as real processes: one ``error:`` line, no traceback, non-zero.

The table covers each tool (gateway, controller, simrig, telemetry, router) and each kind of user
mistake: unknown options and choices, missing and malformed files (``--zenoh-config``, also via
``$ZENOH_CONFIG``, TOML configs, recordings), malformed endpoints, an absent CAN interface, and a
recording with nothing behind its endpoint.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.ports import free_port

REPO = Path(__file__).resolve().parents[1]


def _files(tmp: Path) -> dict[str, str]:
    (tmp / "bad.json5").write_text("{ mode: ")
    (tmp / "bad.toml").write_text("[limits\nmax_rpm = ")
    (tmp / "typo.toml").write_text("[limits]\nmax_rmp = 100\n")
    (tmp / "garbage.rbrec").write_bytes(b"not a recording at all")
    return {"missing": str(tmp / "missing.json5"), "bad_json5": str(tmp / "bad.json5"),
            "bad_toml": str(tmp / "bad.toml"), "typo_toml": str(tmp / "typo.toml"),
            "missing_toml": str(tmp / "missing.toml"), "rec": str(tmp / "out.rbrec"),
            "garbage": str(tmp / "garbage.rbrec"), "csv": str(tmp / "out.csv"),
            "nothing": f"tcp/127.0.0.1:{free_port()}"}


#: (id, argv after ``python -m``, extra environment). ``{name}`` is filled from :func:`_files`.
BAD_INVOCATIONS: list[tuple[str, list[str], dict[str, str]]] = [
    ("gateway-unknown-option", ["gateway", "run", "--bogus"], {}),
    ("gateway-no-subcommand", ["gateway"], {}),
    ("gateway-zenoh-config-missing", ["gateway", "run", "-i", "virtual", "-c", "x", "--zenoh-config", "{missing}"], {}),
    ("gateway-zenoh-config-malformed", ["gateway", "run", "-i", "virtual", "-c", "x", "--zenoh-config", "{bad_json5}"],
     {}),
    ("gateway-zenoh-config-env-missing", ["gateway", "run", "-i", "virtual", "-c", "x"], {"ZENOH_CONFIG": "{missing}"}),
    ("gateway-bad-endpoint", ["gateway", "run", "-i", "virtual", "-c", "x", "-e", "foo:bar"], {}),
    ("gateway-bad-port", ["gateway", "run", "-i", "virtual", "-c", "x", "-l", "tcp/127.0.0.1:99999"], {}),
    ("gateway-absent-can-interface", ["gateway", "run", "-i", "socketcan", "-c", "can0", "--duration", "1",
                                      "--wall-duration", "20"], {}),
    ("gateway-unknown-can-interface", ["gateway", "run", "-i", "nosuchbus", "-c", "x"], {}),
    ("gateway-config-missing", ["gateway", "run", "-i", "virtual", "-c", "x", "--config", "{missing_toml}"], {}),
    ("gateway-config-malformed", ["gateway", "run", "-i", "virtual", "-c", "x", "--config", "{bad_toml}"], {}),
    ("gateway-config-unknown-key", ["gateway", "run", "-i", "virtual", "-c", "x", "--config", "{typo_toml}"], {}),
    ("controller-config-missing", ["controller", "run", "--config", "{missing_toml}"], {}),
    ("controller-unknown-preset", ["controller", "run", "--preset", "nope"], {}),
    ("controller-bad-endpoint", ["controller", "run", "-e", "tcp/localhost"], {}),
    ("controller-no-gateway-there", ["controller", "run", "--start", "-e", "{nothing}", "--wall-duration", "2"], {}),
    ("controller-reproduce-unknown-article", ["controller", "reproduce", "article9"], {}),
    ("controller-program-unknown-action", ["controller", "program", "go"], {}),
    ("controller-program-bad-timeout", ["controller", "program", "start", "--timeout", "0"], {}),
    ("controller-program-zenoh-config-missing", ["controller", "program", "start", "--zenoh-config", "{missing}"], {}),
    ("controller-program-no-controller-there", ["controller", "program", "start", "-e", "{nothing}", "--timeout", "1"],
     {}),
    ("simrig-unknown-formation", ["simrig", "run", "-i", "virtual", "-c", "x", "--formation", "Z"], {}),
    ("simrig-negative-duration", ["simrig", "run", "-i", "virtual", "-c", "x", "--duration", "-1"], {}),
    ("simrig-bench-zenoh-config-missing", ["simrig", "bench", "--zenoh-config", "{missing}"], {}),
    ("simrig-bench-bad-endpoint", ["simrig", "bench", "-e", "foo:bar"], {}),
    ("telemetry-record-nothing-there", ["gateway.telemetry", "record", "--out", "{rec}", "-e", "{nothing}",
                                        "--quiet", "--wall-duration", "1"], {}),
    ("telemetry-export-missing", ["gateway.telemetry", "export", "{missing}", "--csv", "{csv}"], {}),
    ("telemetry-export-garbage", ["gateway.telemetry", "export", "{garbage}", "--csv", "{csv}"], {}),
    ("telemetry-monitor-bad-mode", ["gateway.telemetry", "monitor", "-m", "nonsense"], {}),
    ("router-zenoh-config-malformed", ["gateway.router", "--zenoh-config", "{bad_json5}"], {}),
    ("router-bad-endpoint", ["gateway.router", "-l", "foo:bar"], {}),
    ("router-not-router-mode", ["gateway.router", "-m", "peer"], {}),
]


def run_tool(argv: list[str], env: dict[str, str] | None = None,
             timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    full_env = {k: v for k, v in os.environ.items() if k not in ("ZENOH_CONFIG", "CAN_INTERFACE", "CAN_CHANNEL")}
    full_env.update(env or {})
    return subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, timeout=timeout_s,
                          cwd=REPO, env=full_env, stdin=subprocess.DEVNULL)


@pytest.mark.parametrize(("argv", "env"), [pytest.param(a, e, id=i) for i, a, e in BAD_INVOCATIONS])
def test_bad_invocation_is_one_error_line(argv: list[str], env: dict[str, str], tmp_path: Path) -> None:
    files = _files(tmp_path)
    done = run_tool([a.format(**files) for a in argv], {k: v.format(**files) for k, v in env.items()})
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert done.returncode != 0, done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    assert len(errors) == 1, done.stderr


def test_debug_log_level_shows_the_traceback(tmp_path: Path) -> None:
    files = _files(tmp_path)
    done = run_tool(["gateway", "run", "-i", "virtual", "-c", "x", "--zenoh-config", files["missing"],
                     "--log-level", "DEBUG"])
    assert done.returncode != 0 and "Traceback" in done.stderr and "ConfigError" in done.stderr
