"""The README is for a newcomer, and the documented contract is the code's: generated parts in sync."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from gateway.contract.keys import KEY_SPECS, RigKeys
from gateway.contract_doc import CONTRACT_DOC, render

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def test_readme_is_short_and_shows_the_two_commands_first() -> None:
    lines = README.read_text().splitlines()
    assert len(lines) <= 200
    head = "\n".join(lines[:30])
    assert "make bench" in head and "make test" in head
    assert "python3-venv" in head and "make" in head


@pytest.mark.parametrize("doc", [README, *sorted((ROOT / "docs").glob("*.md")), ROOT / "deploy" / "README.md"],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_exists(doc: Path) -> None:
    missing = [target for target in LINK.findall(doc.read_text())
               if "://" not in target and not target.startswith("mailto:") and not (doc.parent / target).exists()]
    assert missing == []


def test_contract_doc_frame_map_and_key_table_are_generated() -> None:
    text = CONTRACT_DOC.read_text()
    assert render(text) == text, "run: python -m gateway.contract_doc"


def test_every_key_of_the_key_scheme_is_documented_once() -> None:
    keys = RigKeys("x")
    concrete = {getattr(keys, name)[len("rig/x/"):] for name in dir(RigKeys)
                if isinstance(getattr(RigKeys, name), property) and "*" not in getattr(keys, name) and name != "root"}
    documented = [spec.suffix for spec in KEY_SPECS]
    assert len(documented) == len(set(documented))
    assert set(documented) == concrete
