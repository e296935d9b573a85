"""The docs render what they say: one docstring style (Google, as mkdocstrings parses it), no Sphinx roles, one name per row.

mkdocstrings prints a Sphinx role such as ``:meth:`from_degrees``` as it is, and reads an
``Attributes:`` row ``yaw, pitch, roll: ...`` as an attribute named ``yaw,`` of type
``(pitch, roll)``. The fast tests read the sources; ``test_built_site_*`` build the site and
read the HTML a reader gets.
"""

import ast
import html
import logging
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("panogeo", "pap_agent")
ROLE = re.compile(r":(?:py:)?(?:attr|meth|func|class|mod|data|obj|exc|const):`")
RAW_ROLE_HTML = re.compile(r":(?:attr|meth|func|class|mod|data):(?:`|<code>|&#96;)")


def _sources() -> list[Path]:
    return sorted(f for pkg in PACKAGES for f in (ROOT / pkg).rglob("*.py"))


def _docstrings(path: Path):
    """``(line, name, docstring)`` of the module and of every class and function in it."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node, clean=False)
            if doc:
                yield getattr(node, "lineno", 1), getattr(node, "name", "<module>"), doc
    # attribute docstrings: a string right after an assignment (module constants, dataclass fields)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            for a, b in zip(body, body[1:]):
                if isinstance(a, (ast.Assign, ast.AnnAssign)) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str):
                    yield b.lineno, "<attribute>", b.value.value


def test_no_sphinx_roles_in_docstrings():
    found = [f"{f.relative_to(ROOT)}:{line} {name}: {doc[m.start():m.start() + 60].splitlines()[0]}"
             for f in _sources() for line, name, doc in _docstrings(f) for m in ROLE.finditer(doc)]
    assert found == [], "Sphinx roles print raw in mkdocstrings; write `name` (or [`name`][panogeo.name]):\n" + "\n".join(found)


def test_the_role_check_sees_roles():
    assert ROLE.search("see :meth:`Camera.from_degrees` and :py:func:`gaze`")
    assert not ROLE.search("see `Camera.from_degrees`, ``gaze`` and a ratio 3:1")
    assert RAW_ROLE_HTML.search("<p>see :attr:<code>batch_shape</code></p>")


def _griffe_items():
    """``(object path, section kind, item name)`` of every named docstring item, as mkdocstrings' parser reads it."""
    griffe = pytest.importorskip("griffe")
    logging.getLogger("griffe").setLevel(logging.ERROR)
    for pkg in PACKAGES:
        root = griffe.load(pkg, search_paths=[str(ROOT)], docstring_parser="google", resolve_aliases=False, allow_inspection=False)
        stack = [root]
        while stack:
            obj = stack.pop()
            if obj.is_alias:
                continue
            if obj.docstring:
                for section in obj.docstring.parse("google", warn_unknown_params=False):
                    if isinstance(section.value, list):
                        for item in section.value:
                            name = getattr(item, "name", None)
                            if isinstance(name, str) and name:
                                yield obj.path, section.kind.value, name
            stack.extend(obj.members.values())


def test_one_name_per_docstring_row():
    items = list(_griffe_items())
    doubled = [f"{path} {kind}: {name!r}" for path, kind, name in items if "," in name or " " in name.strip()]
    assert doubled == [], "one name per Args/Attributes row (mkdocstrings reads 'a, b: ...' as a name 'a,' of type '(b)'):\n" + "\n".join(doubled)
    assert any(path == "panogeo.camera.Camera" and kind == "attributes" and name == "pitch" for path, kind, name in items)


# ---- the built site ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def site(tmp_path_factory):
    for mod in ("mkdocs", "mkdocstrings", "material"):
        pytest.importorskip(mod)
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]), NO_MKDOCS_2_WARNING="1")
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return out


def _pages(site: Path) -> dict[str, str]:
    return {str(p.relative_to(site)): p.read_text(encoding="utf-8") for p in site.rglob("*.html")}


def _name_cells(page: str) -> list[str]:
    """The text of the Name cell of every row of mkdocstrings' parameter / attribute tables."""
    cells = []
    for table in re.findall(r"<table>(.*?)</table>", page, flags=re.S):
        heads = [re.sub(r"<[^>]+>", "", h).strip() for h in re.findall(r"<th>(.*?)</th>", table, flags=re.S)]
        if heads[:1] == ["Name"]:
            cells += [html.unescape(re.sub(r"<[^>]+>", "", c)).strip() for c in re.findall(r'<tr class="doc-section-item">\s*<td>(.*?)</td>', table, flags=re.S)]
    return cells


def test_built_site_prints_no_raw_roles(site):
    raw = [f"{name}: ...{m.string[max(0, m.start() - 40):m.end() + 40]}..." for name, page in _pages(site).items() for m in RAW_ROLE_HTML.finditer(page)]
    assert raw == []


def test_built_site_attribute_rows_name_one_thing(site):
    pages = _pages(site)
    doubled = [f"{name}: {cell!r}" for name, page in pages.items() for cell in _name_cells(page) if "," in cell or " " in cell]
    assert doubled == []
    cameras = _name_cells(pages[os.path.join("api", "cameras", "index.html")])
    assert {"yaw", "pitch", "roll", "fov_x", "fov_y", "width", "height"} <= set(cameras)  # Camera's attributes, one row each


def test_built_site_has_the_new_pages(site):
    pages = _pages(site)
    pipeline = pages[os.path.join("pipeline", "index.html")]
    assert "trace_chair.png" in pipeline and "Adaptive Gaze" in pipeline
    assert "Recursive Visual Routing" in pages[os.path.join("paper-to-code", "index.html")]
    assert "<table>" in pages[os.path.join("results", "index.html")]  # benchmarks/RESULTS.md, included
    assert "KEPT_VIEW_PIXELS" not in pages[os.path.join("coming-from-py360convert", "index.html")]
