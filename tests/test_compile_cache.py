"""Compiles: bounded over distinct queries, and none in a second process that has the persistent cache."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.monitoring
import numpy as np
import pytest

import panogeo as pg
from pap_agent import compile_cache
from pap_agent.preflight import ArgError

ROOT = Path(__file__).resolve().parents[1]

# Counted as benchmarks/compile_counts.py counts them: every backend compile event, less persistent-cache hits.
_EVENTS = {"compile": 0, "hit": 0}


def _on_duration(event: str, seconds: float, **_) -> None:
    if event == "/jax/core/compile/backend_compile_duration":
        _EVENTS["compile"] += 1


def _on_event(event: str, **_) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _EVENTS["hit"] += 1


jax.monitoring.register_event_duration_secs_listener(_on_duration)
jax.monitoring.register_event_listener(_on_event)


def _compiles() -> int:
    return _EVENTS["compile"] - _EVENTS["hit"]


def _query(rng, erp, erp_hw):
    """A view and a back-projection for a random camera of a random size (as compile_counts.py's workloads)."""
    w, h = int(rng.integers(20, 200)), int(rng.integers(20, 200))
    cam = pg.Camera.from_degrees(rng.uniform(-180, 180), rng.uniform(-80, 80), 0.0, rng.uniform(20, 120), width=w, height=h)
    view = pg.gaze(erp, cam)
    mask = np.asarray(view)[..., 0] > 127  # host work on a jax result: numpy (jnp ops compile per shape)
    res = pg.backproject_window(mask, cam, erp_hw)
    return view, res


def test_distinct_queries_after_warmup_compile_nothing():
    rng = np.random.default_rng(3)
    erp_hw = (96, 192)
    erp = jax.device_put(rng.integers(0, 255, erp_hw + (3,), dtype=np.uint8))
    for _ in range(3):  # warm-up: the kernels for this panorama, dtype and mode compile here
        _query(rng, erp, erp_hw)
    before = _compiles()
    sizes = set()
    for _ in range(12):
        view, res = _query(rng, erp, erp_hw)
        sizes.add(view.shape[:2])
        assert np.asarray(res.valid).any()
    assert len(sizes) == 12  # every query a new view size and window
    assert _compiles() - before == 0


_CHILD = textwrap.dedent(
    """
    import json, sys
    import jax, jax.monitoring
    import numpy as np
    n = {"compile": 0, "hit": 0}
    jax.monitoring.register_event_duration_secs_listener(
        lambda e, s, **k: n.__setitem__("compile", n["compile"] + (e == "/jax/core/compile/backend_compile_duration")))
    jax.monitoring.register_event_listener(lambda e, **k: n.__setitem__("hit", n["hit"] + (e == "/jax/compilation_cache/cache_hits")))
    import panogeo as pg
    folder = pg.enable_compilation_cache()  # the folder from $PANOGEO_COMPILATION_CACHE
    erp = np.random.default_rng(0).integers(0, 255, (64, 128, 3)).astype(np.uint8)
    cam = pg.Camera.from_degrees(30.0, 10.0, 0.0, 70.0, width=50, height=40)
    view = pg.gaze(erp, cam)
    res = pg.backproject_window(view[..., 0] > 100, cam, (64, 128))
    print(json.dumps(dict(folder=str(folder), compiles=n["compile"] - n["hit"], hits=n["hit"], view=int(view.sum()), valid=int(res.valid.sum()))))
    """
)


def _child(cache: Path) -> dict:
    env = dict(os.environ, PANOGEO_COMPILATION_CACHE=str(cache), PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, env=env, check=True, timeout=240)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_second_process_with_the_cache_compiles_nothing(tmp_path):
    cache = tmp_path / "cache"
    first = _child(cache)
    assert first["folder"] == str(cache) and first["compiles"] > 0 and first["hits"] == 0
    assert any(cache.iterdir())
    second = _child(cache)
    assert second["compiles"] == 0 and second["hits"] >= first["compiles"]
    assert (second["view"], second["valid"]) == (first["view"], first["valid"])  # the cached kernels compute the same


def test_default_folder_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.delenv(pg.compile_cache.ENV_VAR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert pg.compile_cache.default_cache_dir() == tmp_path / "panogeo" / "jax"
    monkeypatch.setenv(pg.compile_cache.ENV_VAR, str(tmp_path / "elsewhere"))
    assert pg.compile_cache.default_cache_dir() == tmp_path / "elsewhere"
    for off in ("off", "0", "OFF", "none"):
        monkeypatch.setenv(pg.compile_cache.ENV_VAR, off)
        assert pg.compile_cache.default_cache_dir() is None
        assert pg.enable_compilation_cache() is None  # off: nothing changes


def test_pap_cache_options_anywhere_on_the_command_line(tmp_path):
    argv = ["predict", "x.jpg", "--compilation-cache", str(tmp_path), "--task", "t"]
    assert compile_cache.pop_options(argv) == (["predict", "x.jpg", "--task", "t"], tmp_path)
    assert compile_cache.pop_options([f"--compilation-cache={tmp_path}", "demo"]) == (["demo"], tmp_path)
    assert compile_cache.pop_options(["eval", "--no-compilation-cache", "--out", "o"]) == (["eval", "--out", "o"], False)
    assert compile_cache.pop_options(["demo", "--out", "o"]) == (["demo", "--out", "o"], None)
    with pytest.raises(ArgError, match="needs a folder"):
        compile_cache.pop_options(["demo", "--compilation-cache"])
    assert compile_cache.apply(False) is None


def test_pap_uses_the_cache_folder_and_rejects_a_bad_one(tmp_path):
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("x")
    from pap_agent.cli import main

    assert main(["--compilation-cache", str(not_a_folder), "demo", "--out", str(tmp_path / "o")]) == 2
    # In a fresh process: `pap` turns the cache on in the given folder before any work (here it stops at a missing image).
    code = ("import jax, sys; from pap_agent.cli import main; rc = main(sys.argv[1:]); "
            "print(rc, jax.config.jax_compilation_cache_dir)")
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu")
    env.pop("PANOGEO_COMPILATION_CACHE", None)
    args = ["predict", str(tmp_path / "missing.jpg"), "--task", "t", "--out", str(tmp_path / "o2"), "--scripted-vlm", str(not_a_folder)]
    out = subprocess.run([sys.executable, "-c", code, *args, "--compilation-cache", str(tmp_path / "c")], capture_output=True, text=True, env=env, timeout=240)
    assert out.stdout.split() == ["2", str(tmp_path / "c")]
    env["PANOGEO_COMPILATION_CACHE"] = "off"
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=240)
    assert out.stdout.split() == ["2", "None"]
