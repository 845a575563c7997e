"""Assemble README.md from docs/readme_head.md and the contract sections of docs/*.md.

The README must carry every contract (DBC frame map, Zenoh keys and payloads, CLI flags, public
Python API). Those live, with their detail, in the component documents; this script copies the
named sections verbatim (headings shifted one level down) so README and docs cannot disagree.
Run ``python tools/build_readme.py`` after editing a doc; ``tests/test_readme_contract.py``
fails when README.md is out of date.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
INCLUDE = re.compile(r"^<!-- include (\S+) (#+ .+?)(?: -> (.+?))? -->$")


def section(doc: str, heading: str) -> str:
    """Text of ``heading`` (``## Title``) in ``doc`` up to the next heading of the same or higher level."""
    lines = (DOCS / doc).read_text().splitlines()
    level = len(heading) - len(heading.lstrip("#"))
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == heading)
    except StopIteration:
        raise SystemExit(f"error: {doc} has no heading {heading!r}") from None
    out = [lines[start]]
    fence = False
    for line in lines[start + 1:]:
        if line.startswith("```"):
            fence = not fence
        if not fence and re.match(rf"^#{{1,{level}}} ", line):
            break
        out.append(line)
    return "\n".join(out).rstrip() + "\n"


def demote(text: str) -> str:
    """One more ``#`` on every heading outside code fences."""
    out, fence = [], False
    for line in text.splitlines():
        if line.startswith("```"):
            fence = not fence
        out.append("#" + line if not fence and line.startswith("#") else line)
    return "\n".join(out) + "\n"


def build() -> str:
    from gateway.dbc_doc import BEGIN_MARK, END_MARK, frame_map_markdown

    parts = []
    for line in (DOCS / "readme_head.md").read_text().splitlines():
        m = INCLUDE.match(line.strip())
        if m:
            text = demote(section(m.group(1), m.group(2))).rstrip("\n")
            if m.group(3):  # a README title for the section ("-> New title")
                first, _, rest = text.partition("\n")
                text = first[: len(first) - len(first.lstrip("#"))] + " " + m.group(3) + "\n" + rest
            parts.append(text)
            parts.append(f"\n*(from [docs/{m.group(1)}](docs/{m.group(1)}))*")
        elif line.strip() == "<!-- frame-map -->":
            parts.append(BEGIN_MARK + "\n" + frame_map_markdown() + END_MARK)
        else:
            parts.append(line)
    return "\n".join(parts).rstrip() + "\n"


def main() -> int:
    text = build()
    if "--check" in sys.argv[1:]:
        return 0 if (ROOT / "README.md").read_text() == text else 1
    (ROOT / "README.md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
