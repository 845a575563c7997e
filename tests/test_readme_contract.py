"""The README documents the contracts exactly: its frame map is the DBC's."""

from __future__ import annotations

from pathlib import Path

from gateway.dbc_doc import BEGIN_MARK, END_MARK, frame_map_markdown

README = Path(__file__).resolve().parent.parent / "README.md"


def test_readme_frame_map_matches_dbc() -> None:
    text = README.read_text()
    start = text.index(BEGIN_MARK) + len(BEGIN_MARK) + 1
    end = text.index(END_MARK)
    assert text[start:end] == frame_map_markdown()


def test_readme_shows_the_two_commands() -> None:
    text = README.read_text()
    assert "make bench" in text and "make test" in text


def test_readme_is_built_from_the_component_docs() -> None:
    """README.md is tools/build_readme.py's output: the contract sections are the docs' own."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("build_readme", README.parent / "tools" / "build_readme.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert README.read_text() == module.build(), "run: python tools/build_readme.py"
