"""The import graph enforces the architecture: controller and simrig see only ``gateway.contract``.

Walks every module's AST (no import is executed) and fails on:

- a ``controller`` or ``simrig`` module importing any part of ``gateway`` outside ``gateway.contract``;
- a ``gateway`` module importing ``controller`` or ``simrig`` (the contract must not depend upward);
- a ``gateway.contract`` module that opens a Zenoh session or a CAN bus (it is pure contract).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Calls that open I/O resources; none may appear inside gateway/contract/.
FORBIDDEN_CONTRACT_CALLS = {
    "zenoh.open",
    "zenoh.Session",
    "can.Bus",
    "can.interface.Bus",
    "can.ThreadSafeBus",
    "can.Notifier",
    "create_bus_from_namespace",
    "can.cli.create_bus_from_namespace",
}


def _modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _imported_names(tree: ast.AST, module_path: Path) -> list[tuple[int, str]]:
    """Every absolute module name imported by ``tree`` (relative imports resolved)."""
    names: list[tuple[int, str]] = []
    package_parts = list(module_path.relative_to(ROOT).with_suffix("").parts[:-1])
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package_parts[: len(package_parts) - node.level + 1]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            names.append((node.lineno, mod))
            # ``from gateway import bridge`` imports gateway.bridge, not just gateway.
            names.extend((node.lineno, f"{mod}.{alias.name}") for alias in node.names if mod == "gateway")
    return names


def _dotted(node: ast.AST) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return f"{_dotted(node.value)}.{node.attr}"
    return ""


def import_violations(package: str) -> list[str]:
    """Human-readable rule violations of one top-level package."""
    found: list[str] = []
    for path in _modules(package):
        tree = ast.parse(path.read_text(), filename=str(path))
        rel = path.relative_to(ROOT)
        for lineno, name in _imported_names(tree, path):
            top = name.split(".")[0]
            if package in ("controller", "simrig") and top == "gateway":
                if name != "gateway" and not (name == "gateway.contract" or name.startswith("gateway.contract.")):
                    found.append(f"{rel}:{lineno} imports {name} (only gateway.contract is allowed)")
                if name == "gateway":
                    found.append(f"{rel}:{lineno} imports gateway itself (import from gateway.contract)")
            if package == "gateway" and top in ("controller", "simrig"):
                found.append(f"{rel}:{lineno} imports {name} (gateway must not depend on {top})")
    return found


def contract_io_violations() -> list[str]:
    found: list[str] = []
    for path in _modules("gateway/contract"):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                name = _dotted(node.func)
                if name in FORBIDDEN_CONTRACT_CALLS or name.split(".")[-1] in ("open",) and name.startswith("zenoh"):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} calls {name}")
    return found


@pytest.mark.parametrize("package", ["controller", "simrig", "gateway"])
def test_package_respects_the_import_rule(package: str) -> None:
    assert import_violations(package) == []


def test_contract_opens_no_zenoh_session_or_can_bus() -> None:
    assert contract_io_violations() == []


def test_the_rule_catches_a_forbidden_import(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Guard the guard: a controller module importing the gateway runtime is reported."""
    fake_root = tmp_path
    (fake_root / "controller").mkdir()
    (fake_root / "controller" / "bad.py").write_text("from gateway.bridge import Gateway\nimport gateway.config\n")
    (fake_root / "controller" / "good.py").write_text("from gateway.contract.keys import RigKeys\n")
    (fake_root / "gateway" / "contract").mkdir(parents=True)
    (fake_root / "gateway" / "contract" / "io.py").write_text("import zenoh\ns = zenoh.open(None)\n")
    monkeypatch.setattr(__import__(__name__, fromlist=["ROOT"]), "ROOT", fake_root)
    bad = import_violations("controller")
    assert len(bad) == 2 and all("bad.py" in b for b in bad)
    assert contract_io_violations() == ["gateway/contract/io.py:2 calls zenoh.open"]
