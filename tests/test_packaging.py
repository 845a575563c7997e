"""Packaging: a lean base install (no matplotlib, no python-can-remote), extras that say their name.

The import-blocker tests run the real CLIs in a subprocess whose ``sys.meta_path`` refuses
``matplotlib`` and ``can_remote``, as on a rig installed with ``pip install rigbus`` (no extras).
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())

#: Runs ``python -m MODULE ARGS...`` with the optional packages made unimportable.
BLOCKED_RUN = """
import runpy, sys
BLOCKED = {"matplotlib", "can_remote"}
class Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked by the test)", name=name)
        return None
sys.meta_path.insert(0, Blocker())
module, *args = sys.argv[1:]
sys.argv = [module, *args]
runpy.run_module(module, run_name="__main__", alter_sys=True)
"""


def run_without_extras(*argv: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", BLOCKED_RUN, *argv], capture_output=True, text=True,
                          timeout=timeout_s, cwd=ROOT, stdin=subprocess.DEVNULL)


def _names(requirements: list[str]) -> set[str]:
    import re

    return {re.split(r"[<>=!~\[; ]", r, maxsplit=1)[0].lower() for r in requirements}


def test_base_install_has_neither_matplotlib_nor_python_can_remote() -> None:
    project = PYPROJECT["project"]
    base = _names(project["dependencies"])
    assert "matplotlib" not in base and "python-can-remote" not in base
    extras = {name: _names(reqs) for name, reqs in project["optional-dependencies"].items()}
    assert extras["plot"] == {"matplotlib"} and extras["desk"] == {"python-can-remote"}
    assert {"matplotlib", "python-can-remote", "pytest"} <= extras["test"]


def test_make_installs_every_extra() -> None:
    makefile = (ROOT / "Makefile").read_text()
    line = next(x for x in makefile.splitlines() if "pip install" in x and "-e" in x)
    installed = set(line.split("[", 1)[1].split("]", 1)[0].split(","))
    assert installed == set(PYPROJECT["project"]["optional-dependencies"])


def test_declared_package_data_exists() -> None:
    for package, patterns in PYPROJECT["tool"]["setuptools"]["package-data"].items():
        for pattern in patterns:
            assert list((ROOT / package).glob(pattern)), f"{package}: {pattern} matches no file"


@pytest.mark.parametrize("argv", [["gateway", "run", "--help"], ["controller", "run", "--help"],
                                  ["simrig", "run", "--help"], ["gateway.router", "--help"],
                                  ["gateway.telemetry", "record", "--help"]])
def test_rig_commands_run_without_the_extras(argv: list[str]) -> None:
    done = run_without_extras(*argv)
    assert done.returncode == 0, done.stderr
    assert "usage:" in done.stdout


@pytest.mark.parametrize(("argv", "extra"), [
    (["gateway.telemetry", "plot", "x.mcap", "--png", "x.png"], "plot"),
    (["simrig", "run", "--serve-can", "127.0.0.1:0", "--duration", "1"], "desk"),
    (["gateway", "run", "-i", "remote", "-c", "ws://127.0.0.1:9/", "--wall-duration", "20"], "desk"),
    (["gateway", "bench", "--samples", "10"], "desk"),
])
def test_a_missing_extra_names_itself(argv: list[str], extra: str) -> None:
    done = run_without_extras(*argv)
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    assert len(errors) == 1 and f"install rigbus[{extra}]" in errors[0], done.stderr


#: Product modules that need an extra at import time (each is imported only through import_extra).
NEEDS_AN_EXTRA = {"gateway.telemetry.plot": "matplotlib", "simrig.canserver": "can_remote"}


def test_every_other_product_module_imports_without_the_extras() -> None:
    """The whole runtime (gateway bridge and CAN link, controller loop, simrig node...) on a base install."""
    modules = sorted(
        ".".join(path.relative_to(ROOT).with_suffix("").parts)
        for package in ("gateway", "controller", "simrig")
        for path in (ROOT / package).rglob("*.py")
        if path.name not in ("__main__.py",)
    )
    modules = [m.removesuffix(".__init__") for m in modules]
    script = BLOCKED_RUN.split("module, *args")[0] + (
        "import importlib, json\nfailed = {}\n"
        f"for name in {modules!r}:\n"
        "    try:\n        importlib.import_module(name)\n"
        "    except ModuleNotFoundError as e:\n        failed[name] = e.name.split('.')[0]\n"
        "print(json.dumps(failed))\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    import json

    assert json.loads(done.stdout.splitlines()[-1]) == NEEDS_AN_EXTRA
