"""Packaging: declared dependencies are the imported ones, package data exists, panogeo needs only jax + numpy,
and ``pap`` without the agent extra names the extra instead of failing on an import."""

import ast
import subprocess
import sys
import textwrap
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
DIST_MODULES = {"pillow": "PIL", "griffelib": "griffe", "opencv-python-headless": "cv2", "pytest-timeout": None, "pyequilib": "equilib",
                "mkdocs-material": "material"}
AGENT_ONLY = ["cv2", "PIL", "torch", "transformers", "httpx", "tqdm", "markdown", "simplejpeg", "json_repair"]


def _dist_name(req: str) -> str:
    for sep in "<>=![; ":
        req = req.split(sep)[0]
    return req.strip().lower()


def _module(dist: str) -> str | None:
    return DIST_MODULES.get(dist, dist.replace("-", "_"))


def _imports(folder: Path) -> set[str]:
    out = set()
    for f in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                out |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                out.add(node.module.split(".")[0])
            elif isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "importorskip" and node.args and isinstance(node.args[0], ast.Constant):
                out.add(str(node.args[0].value).split(".")[0])
    return out - set(sys.stdlib_module_names) - {"panogeo", "pap_agent", "tests", "_results"}


INDIRECT = {"accelerate": "transformers' device_map", "scipy": "transformers' OWLv2 image processor", "ml_dtypes": "jax's dtypes, bounded for its import time"}
"""Runtime requirements the code reaches only through another package (declared, never imported)."""
TEST_EXTRAS = ("test", "browser-test", "docs")  # docs: the site is built by tests/test_docs.py
TOOL_EXTRAS = ("bench", "all")


def test_every_declared_dependency_is_imported_and_every_import_declared():
    proj = PYPROJECT["project"]
    extras = proj["optional-dependencies"]
    code = _imports(ROOT / "panogeo") | _imports(ROOT / "pap_agent")
    runtime = {_module(_dist_name(r)) for r in proj["dependencies"]}
    for name, reqs in extras.items():
        if name not in TEST_EXTRAS + TOOL_EXTRAS:
            runtime |= {_module(_dist_name(r)) for r in reqs}
    assert runtime - code - set(INDIRECT) == set(), "declared for the library but never imported"
    assert code - runtime == set(), "imported by the library but not declared"
    tests = _imports(ROOT / "tests")
    declared_tests = {_module(_dist_name(r)) for name in TEST_EXTRAS for r in extras.get(name, [])} - {None}
    assert declared_tests - tests == set(), "declared for the tests but never imported"
    # The tests run with the library's extras; playwright is optional (the browser tests skip without it) and
    # setuptools is the build backend (build-system.requires), used by the wheel test.
    assert tests - declared_tests - runtime - {"playwright", "setuptools"} == set()
    assert "setuptools" in str(PYPROJECT["build-system"]["requires"])
    assert "typer" not in str(proj)


def test_package_data_entries_match_files():
    for package, globs in PYPROJECT["tool"]["setuptools"]["package-data"].items():
        for g in globs:
            assert list((ROOT / package.replace(".", "/")).glob(g)), f"{package}: {g} matches nothing"


_BLOCK = textwrap.dedent(
    """
    import importlib.abc, sys
    BLOCKED = {blocked!r}
    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
    sys.meta_path.insert(0, Block())
    """
)


def _run_without(modules, body: str) -> subprocess.CompletedProcess:
    code = _BLOCK.format(blocked=set(modules)) + textwrap.dedent(body)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)


def test_panogeo_alone_needs_only_jax_and_numpy():
    r = _run_without(AGENT_ONLY, """
        import numpy as np, panogeo as pg
        cam = pg.Camera.from_degrees(30.0, 0.0, 0.0, 60.0, width=16, height=16)
        view = pg.gaze(np.zeros((32, 64, 3), np.uint8), cam)
        print(view.shape)
        """)
    assert r.returncode == 0, r.stderr
    assert "(16, 16, 3)" in r.stdout


def test_pap_without_the_agent_extra_names_the_extra(tmp_path):
    r = _run_without(AGENT_ONLY, f"""
        from pap_agent.cli import main
        try:
            main(["--help"])
        except SystemExit as e:
            assert e.code == 0
        rc = main(["predict", "{tmp_path / 'p.jpg'}", "--task", "x", "--out", "{tmp_path / 'o'}", "--detector", "color:1,2,3", "--segmenter", "box"])
        print("rc", rc)
        print("rc", main(["eval", "synth", "{tmp_path / 'synth'}"]))
        """)
    assert r.returncode == 0, r.stderr
    assert "usage: pap" in r.stdout and r.stdout.count("rc 2") == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("pap: error: this command needs the 'agent' extra") and "pip install 'panogeo[agent]'" in line for line in lines), r.stderr


def test_the_wheel_holds_the_packages_and_their_data(tmp_path):
    pytest.importorskip("setuptools")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(ROOT)], capture_output=True, text=True, timeout=600)
    if r.returncode != 0 and "No module named pip" in r.stderr:
        pytest.skip("pip is not available")
    assert r.returncode == 0, r.stderr
    (wheel,) = tmp_path.glob("panogeo-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "panogeo/py.typed" in names and "pap_agent/py.typed" in names and "pap_agent/eval/runner.py" in names
    assert not any(n.startswith("tests/") for n in names)
    meta = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("METADATA"))).decode()
    assert "Requires-Dist: jax" in meta and "typer" not in meta
