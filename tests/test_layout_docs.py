"""The layout as the docs state it (issue 13): the README's layout section matches the tree
(the reference: the file system), and each module's docstring says what it is for in one or
two lines (its first paragraph).

Every module of ``mjcoop/``, ``controllers/``, ``hil/`` and ``benchmarks/`` must be named
under its own folder's entry, and every folder entry the README names must exist."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("mjcoop", "controllers", "hil", "benchmarks")
DESCRIPTION_COLUMN = 19  # where the descriptions start in the README's layout block


def _layout_block() -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Layout\n", 1)[1]
    return section.split("```\n", 2)[1].splitlines()


def _entries() -> dict[str, str]:
    """Folder path (``mjcoop/sim/``) -> the names and descriptions of its entries."""
    out: dict[str, str] = {}
    stack: list[tuple[int, str]] = []
    current = ""
    for line in _layout_block():
        m = re.match(r"^( *)([A-Za-z_][\w.]*/?)(?=\s|$)", line)
        if m and len(m.group(1)) < DESCRIPTION_COLUMN - 2:
            indent, name = len(m.group(1)), m.group(2)
            while stack and stack[-1][0] >= indent:
                stack.pop()
            parent = stack[-1][1] if stack else ""
            out[parent] = out.get(parent, "") + " ; " + line  # ends the item before it
            if name.endswith("/"):
                stack.append((indent, parent + name))
                current = parent + name
                out[current] = out.get(current, "") + " " + line[m.end(2):]
            else:
                current = parent
        else:
            out[current] = out.get(current, "") + " " + line
    return out


def _modules() -> list[Path]:
    return [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))
            if p.stem not in ("__init__", "__main__") and "__pycache__" not in p.parts]


def test_every_module_is_named_under_its_folder():
    missing = [m for m in _modules() if not _named(m, _entries())]
    assert not missing, f"modules the README's layout does not name: {missing}"


def _named(module: Path, entries: dict[str, str]) -> bool:
    """``module`` is an entry of its folder (``name.py``), or an item of its folder's
    list (after the start, a comma, colon, semicolon or parenthesis, and followed by one
    of those or the end): a word in a description ("the results table") does not count."""
    folder = module.parent.relative_to(ROOT).as_posix() + "/"
    text = " ".join(entries.get(folder, "").split())
    name = re.escape(module.stem)
    return bool(re.search(rf"(?<![\w.]){name}\.py(?!\w)", text)
                or re.search(rf"(?:^|[,:;(])\s*{name}(?=\s*(?:[(,;:)]|$))", text))


def test_a_module_named_only_in_a_description_is_missing():
    """The check itself: with ``table.py``'s entry taken out of the layout, the words
    "channel table" and "results table" left in the block do not name it."""
    entries = _entries()
    cut = {k: v.replace("table.py", "") for k, v in entries.items()}
    assert "table" in cut["mjcoop/"]
    assert not _named(ROOT / "mjcoop" / "table.py", cut)
    assert _named(ROOT / "mjcoop" / "table.py", entries)


def test_every_folder_the_layout_names_exists():
    absent = [f for f in _entries() if f and not (ROOT / f).is_dir()]
    assert not absent, f"folders in the README's layout that do not exist: {absent}"


def test_the_parser_sees_the_layers():
    """A check of this test's own parsing: the layers' folders are found, with text."""
    entries = _entries()
    for f in ("mjcoop/inputs/", "mjcoop/plant/", "mjcoop/sim/", "mjcoop/outputs/",
              "mjcoop/cli/", "controllers/", "hil/"):
        assert f in entries and len(entries[f].split()) > 3, f


def test_each_module_says_what_it_is_for_in_one_or_two_lines():
    long = {}
    every = [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))
             if "__pycache__" not in p.parts]
    for p in every:
        doc = ast.get_docstring(ast.parse(p.read_text()))
        n = len(doc.split("\n\n")[0].splitlines()) if doc else 0
        if not 1 <= n <= 2:
            long[p.relative_to(ROOT).as_posix()] = n
    assert not long, f"modules whose docstring does not open with a one- or two-line purpose: {long}"
