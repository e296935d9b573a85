"""The prose pages say what the code does: the paper-to-code page names only what exists, covers every
section of the paper, and no page advertises a name the code no longer has."""

import argparse
import ast
import re
from pathlib import Path

import pytest

import panogeo

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAPER_TO_CODE = DOCS / "paper-to-code.md"
PAPER = ROOT.parent / "shared" / "paper" / "PAP-paper.tex"  # the paper's source, where this checkout has it
CODE_DIRS = ("panogeo", "pap_agent", "tests", "benchmarks", "docs")
REMOVED = ("KEPT_VIEW_PIXELS", "kept_bytes", "release_kept_memory", "view_budget")  # gone with issue 33's one path


def _code_names() -> tuple[set[str], set[str]]:
    """``(defined, quoted)``: the names the code defines (functions, classes, their parameters, assigned
    names and attributes) and the strings it quotes (JSON keys such as ``"grid_boxes"``)."""
    defined, quoted = set(), set()
    for d in CODE_DIRS:
        for f in (ROOT / d).rglob("*.py"):
            for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    defined.add(node.name)
                elif isinstance(node, ast.arg):
                    defined.add(node.arg)
                elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                    defined.add(node.id)
                elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                    defined.add(node.attr)
                elif isinstance(node, ast.Constant) and isinstance(node.value, str) and re.fullmatch(r"\w+", node.value):
                    quoted.add(node.value)
    return defined, quoted


def _defined_names() -> set[str]:
    return _code_names()[0]


def _table_rows(text: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip().strip("|").split("|")] for line in text.splitlines()
            if line.startswith("|") and not re.match(r"^\|[-| ]+\|$", line)]


def test_paper_to_code_names_exist():
    text = PAPER_TO_CODE.read_text(encoding="utf-8")
    spans = set(re.findall(r"`([^`]+)`", text))
    defined, quoted = _code_names()
    paths = [s for s in spans if re.fullmatch(r"[\w./-]+\.(py|md)|[\w/-]+/", s) and "/" in s]
    identifiers = [s for s in spans if re.fullmatch(r"[A-Za-z_]\w*(\.\w+)?", s) and not s.endswith(".py")]
    assert len(paths) > 20 and len(identifiers) > 40  # the page names its code
    missing_paths = sorted(p for p in paths if not (ROOT / p).exists())
    missing_names = sorted(s for s in identifiers if s.split(".")[-1] not in defined and s not in quoted)
    assert missing_paths == []
    assert missing_names == []


def test_paper_to_code_flags_exist():
    pytest.importorskip("PIL")
    from pap_agent.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    known = {o for p in sub.choices.values() for a in p._actions for o in a.option_strings}
    flags = set(re.findall(r"(?<![\w-])--[a-z][\w-]*", PAPER_TO_CODE.read_text(encoding="utf-8")))
    assert {"--gaze", "--max-depth", "--route-width", "--margin-deg"} <= flags
    assert sorted(flags - known) == []


def _paper_sections(tex: str) -> list[str]:
    """Titles of the paper's sections and subsections (a section with subsections stands for them), macros resolved."""
    tex = tex.replace(r"\dataset", "PAP-12K").replace(r"\method", "PAP").replace("~", " ")
    heads = re.findall(r"^\\(section|subsection)\{(.*?)\}\s*$", tex, flags=re.M)
    titles = []
    for i, (kind, title) in enumerate(heads):
        title = re.sub(r"\s+", " ", re.sub(r"\\\w+\{?|\}", "", title)).strip()
        has_subsections = i + 1 < len(heads) and heads[i + 1][0] == "subsection"
        if kind == "subsection" or not has_subsections:
            titles.append(title)
    return titles


@pytest.mark.skipif(not PAPER.is_file(), reason="the paper's source (../shared/paper) is not in this checkout")
def test_paper_to_code_covers_every_section():
    sections = _paper_sections(PAPER.read_text(encoding="utf-8"))
    assert "Adaptive Gaze" in sections and "Managing Cascading Errors" in sections and len(sections) >= 25
    rows = [r[0].lower() for r in _table_rows(PAPER_TO_CODE.read_text(encoding="utf-8"))]
    uncovered = [s for s in sections if not any(s.lower() in r for r in rows)]
    assert uncovered == []


def test_no_page_names_removed_code():
    for name in REMOVED:
        assert not hasattr(panogeo, name) and name not in _defined_names()
    pages = [ROOT / "README.md", *DOCS.rglob("*.md")]
    found = [f"{p.relative_to(ROOT)}: {name}" for p in pages for name in REMOVED if name in p.read_text(encoding="utf-8")]
    assert found == []
