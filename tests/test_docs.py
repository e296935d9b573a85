"""The API reference site: it builds with warnings as errors, documents every public name, and its examples run."""

import ast
import importlib
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import panogeo

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
PAGES = sorted(DOCS.rglob("*.md"))
PUBLIC_MODULES = ["panogeo", "panogeo.peers", "panogeo.frames", "panogeo.conventions", "panogeo.torch"]
PEERS = {"py360convert", "pytorch360convert", "equilib", "torch", "cv2"}


def test_site_builds_strict(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    pytest.importorskip("material")  # mkdocs-material
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]), NO_MKDOCS_2_WARNING="1")
    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    html = (site / "api" / "views" / "index.html").read_text()
    assert "gaze_coordinates" in html and "sampling map of a view" in html  # rendered from the docstring
    assert "from_py360convert" in (site / "api" / "cameras" / "index.html").read_text()


def _own_doc(obj) -> str | None:
    if inspect.isclass(obj):
        doc = obj.__dict__.get("__doc__")
        # A dataclass without a docstring gets its signature as __doc__.
        return None if doc is None or doc.startswith(f"{obj.__name__}(") else doc
    if inspect.ismodule(obj) or inspect.isroutine(obj):
        return obj.__doc__
    return None


def _attribute_docs() -> dict[str, str]:
    """Docstrings of module-level constants (the string that follows the assignment), across panogeo's modules."""
    docs = {}
    for f in (ROOT / "panogeo").glob("*.py"):
        body = ast.parse(f.read_text(encoding="utf-8")).body
        for node, nxt in zip(body, body[1:]):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
            if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str):
                docs.update({t.id: nxt.value.value for t in targets if isinstance(t, ast.Name)})
    return docs


def _public_names():
    for mod_name in PUBLIC_MODULES:
        if mod_name == "panogeo.torch":
            pytest.importorskip("torch")
        mod = importlib.import_module(mod_name)
        names = getattr(mod, "__all__", None) or [  # conventions.py: everything it defines
            n for n, o in vars(mod).items() if not n.startswith("_") and not inspect.ismodule(o) and getattr(o, "__module__", mod_name) == mod_name]
        for name in names:
            yield mod_name, name, getattr(mod, name)


def test_every_public_name_has_a_docstring():
    attr_docs = _attribute_docs()
    missing = []
    for mod_name, name, obj in _public_names():
        doc = _own_doc(obj) if (inspect.isclass(obj) or inspect.ismodule(obj) or inspect.isroutine(obj)) else attr_docs.get(name)
        if not doc or len(doc.strip()) < 10:
            missing.append(f"{mod_name}.{name}")
        if inspect.isclass(obj):  # public methods and properties of public classes too
            for attr, member in vars(obj).items():
                target = member.fget if isinstance(member, property) else getattr(member, "__func__", member)
                if not attr.startswith("_") and inspect.isroutine(target) and not (target.__doc__ or "").strip():
                    missing.append(f"{mod_name}.{name}.{attr}")
    assert missing == []


def test_every_public_name_is_on_an_api_page():
    text = "\n".join(p.read_text() for p in (DOCS / "api").glob("*.md"))
    directives = set(re.findall(r"^::: ([\w.]+)$", text, flags=re.M))
    modules_rendered = {d for d in directives if d in PUBLIC_MODULES or d.count(".") == 1 and inspect.ismodule(getattr(panogeo, d.split(".")[1], None))}
    absent = [f"panogeo.{n}" for n in panogeo.__all__ if f"panogeo.{n}" not in directives | modules_rendered]
    assert absent == []
    for page in ("peers", "frames", "torch", "conventions"):
        assert f"panogeo.{page}" in directives


NOT_RUN = "<!-- not run"  # an HTML comment on the line before a block that needs what CI has not (served models)


def _code_blocks(page: Path) -> list[str]:
    """The page's ``python`` blocks, less those marked ``<!-- not run ... -->`` on the line before."""
    blocks = re.findall(r"^([^\n]*)\n```python\n(.*?)^```", "\n" + page.read_text(), flags=re.M | re.S)
    return [code for before, code in blocks if not before.lstrip().startswith(NOT_RUN)]


def _write_example_panorama(path: Path) -> None:
    """The ``pano.jpg`` the README's and the five-minute page's examples read: a smooth 256x512 panorama."""
    from PIL import Image

    d = np.asarray(panogeo.lonlat_to_vec(*panogeo.erp_grid_lonlat((256, 512))))
    Image.fromarray(np.round((np.cos(3 * d) + 1) * 127.5).astype(np.uint8)).save(path)


def test_code_blocks_honour_not_run(tmp_path):
    page = tmp_path / "blocks.md"
    page.write_text("```python\na = 1\n```\n<!-- not run: needs a server -->\n```python\nb = 2\n```\ntext\n\n```python\nc = 3\n```\n")
    assert _code_blocks(page) == ["a = 1\n", "c = 3\n"]
    readme = _code_blocks(README)
    assert len(readme) == 1 and "pg.gaze" in readme[0]  # the library example runs; the served-model one is marked


@pytest.mark.parametrize("page", [p for p in [README, *PAGES] if _code_blocks(p)], ids=lambda p: str(p.relative_to(ROOT)))
def test_docs_examples_run(page, capsys, tmp_path, monkeypatch):
    pytest.importorskip("PIL")
    monkeypatch.chdir(tmp_path)  # the examples read pano.jpg from the working directory
    _write_example_panorama(tmp_path / "pano.jpg")
    namespace: dict = {"__name__": f"docs_{page.stem}"}
    for i, block in enumerate(_code_blocks(page)):
        try:
            exec(compile(block, f"{page.relative_to(ROOT)}[block {i}]", "exec"), namespace)  # noqa: S102
        except ModuleNotFoundError as e:
            if e.name in PEERS:
                pytest.skip(f"{e.name} is not installed")
            raise


def test_the_pages_cover_each_peer():
    names = {p.stem for p in PAGES}
    assert {"coming-from-py360convert", "coming-from-pytorch360convert", "coming-from-equilib", "torch", "frames"} <= names
    nav = (ROOT / "mkdocs.yml").read_text()
    for p in PAGES:
        assert str(p.relative_to(DOCS)) in nav, f"{p} is not in mkdocs.yml's nav"
