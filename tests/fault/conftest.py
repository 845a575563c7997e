"""Fixtures of the fault suite (real processes on loopback) and its summary table in the terminal."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.fault.harness import FAULT_TABLE, RigOptions, RigProcesses, format_table


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    outcome = yield
    report = outcome.get_result()
    if report.when == "call":
        item.stash[_FAILED] = report.failed


_FAILED = pytest.StashKey[bool]()


@pytest.fixture
def make_rig(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Callable[..., RigProcesses]]:
    """Factory: ``make_rig(speed=4, controller=True, transport=False, ...)`` starts the processes.

    Everything started is stopped at teardown; on a failure the processes' logs are printed.
    """
    started: list[RigProcesses] = []

    def factory(**options: object) -> RigProcesses:
        rig = RigProcesses(tmp_path / f"rig{len(started)}", RigOptions(**options))  # type: ignore[arg-type]
        started.append(rig)
        rig.start()
        return rig

    (tmp_path / "rig0").mkdir()
    for i in range(1, 4):
        (tmp_path / f"rig{i}").mkdir()
    yield factory
    for rig in started:
        if request.node.stash.get(_FAILED, True):
            print(rig.logs())
        rig.close()


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if FAULT_TABLE:
        terminalreporter.section("fault injection summary")
        terminalreporter.write_line(format_table(FAULT_TABLE))
