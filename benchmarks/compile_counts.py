"""How often panogeo compiles over a sequence of distinct queries, and what a compile costs.

Three workloads, each a fresh sequence of distinct inputs (seeded), split into
``--warmup`` queries and ``--queries`` measured queries:

- ``pipeline``: ``pap_agent.predict`` on a 11904x5952 JPEG with random routing
  answers (one cell, two or three connected cells, or a small target zoomed
  into one or two sub-cells), a constant detector and segmenter;
- ``backproject``: ``backproject_window`` of a 1200 px view mask for random
  cameras (any yaw, pitch within 80 degrees, FoV 20..120 degrees, aspect
  0.5..1), onto 11904x5952;
- ``gaze``: ``gaze`` of those cameras from a 5952x2976 panorama.

Compiles are counted two ways: every XLA backend compile in the process (jax's
``/jax/core/compile/backend_compile_duration`` event: kernels and eager ops
alike; less ``/jax/compilation_cache/cache_hits``, which JAX times under the
same event when ``--compilation-cache`` gives the persistent cache), and the growth of the jit caches of panogeo's own jitted functions
(``_cache_size()``). Cold = a query that compiled, warm = one that did not.
Writes a section of benchmarks/RESULTS.md (``--no-write`` prints only).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.monitoring
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
MARKER = "<!-- compiles -->"
WORKLOADS = ("pipeline", "backproject", "gaze")

_COMPILES = {"n": 0, "seconds": 0.0}


def _on_event(event: str, seconds: float, **_) -> None:
    if event == "/jax/core/compile/backend_compile_duration":
        _COMPILES["n"] += 1
        _COMPILES["seconds"] += seconds


def _on_hit(event: str, **_) -> None:
    # JAX times a persistent-cache hit under the same event as a compile: a hit is not a compile.
    if event == "/jax/compilation_cache/cache_hits":
        _COMPILES["n"] -= 1
        _COMPILES["hits"] = _COMPILES.get("hits", 0) + 1


jax.monitoring.register_event_duration_secs_listener(_on_event)
jax.monitoring.register_event_listener(_on_hit)


def kernel_cache_sizes() -> dict[str, int]:
    """Entries in the jit cache of every jitted function defined in panogeo."""
    import importlib
    import pkgutil

    import panogeo

    out, seen = {}, set()
    for info in pkgutil.iter_modules(panogeo.__path__):
        mod = importlib.import_module(f"panogeo.{info.name}")
        for name, obj in vars(mod).items():
            # A jitted function imported into other modules is counted once, under its own module.
            if not isinstance(obj, type) and hasattr(obj, "_cache_size") and getattr(obj, "__module__", "") == mod.__name__ and id(obj) not in seen:
                seen.add(id(obj))
                out[f"{info.name}.{name}"] = obj._cache_size()
    return out


def run_sequence(calls) -> list[dict]:
    """Run each call, recording seconds, backend compiles and kernel-cache growth."""
    rows = []
    for call in calls:
        n0, s0, k0 = _COMPILES["n"], _COMPILES["seconds"], sum(kernel_cache_sizes().values())
        t = time.perf_counter()
        extra = call()
        seconds = time.perf_counter() - t
        row = dict(seconds=seconds, compiles=_COMPILES["n"] - n0, compile_seconds=_COMPILES["seconds"] - s0,
                   kernel_compiles=sum(kernel_cache_sizes().values()) - k0)
        row.update(extra or {})  # a pipeline query reports its own seconds, the scripted VLM's excluded
        rows.append(row)
    return rows


def pipeline_calls(jpeg: str, answers: list[list[dict]]):
    from _queries import run_query

    return [lambda a=a: {k: v for k, v in run_query(jpeg, a).items() if k != "mask"} for a in answers]


def random_cameras(rng: np.random.Generator, n: int) -> list[dict]:
    """Angles (degrees) and sizes of ``n`` random 1200 px views."""
    out = []
    for _ in range(n):
        fov = float(rng.uniform(20, 120))
        out.append(dict(yaw=float(rng.uniform(-180, 180)), pitch=float(rng.uniform(-80, 80)), roll=0.0, fov_x=fov,
                        width=1200, height=int(rng.integers(600, 1201))))
    return out


def geometry_calls(kind: str, cameras: list[dict]):
    import panogeo as pg

    erp_dev = jax.device_put(np.random.default_rng(0).integers(0, 255, (2976, 5952, 3), dtype=np.uint8))

    def make(c):
        cam = pg.Camera.from_degrees(c["yaw"], c["pitch"], c["roll"], c["fov_x"], width=c["width"], height=c["height"])
        yy, xx = np.mgrid[0 : cam.height, 0 : cam.width]
        mask = (xx - cam.width / 2) ** 2 + (yy - cam.height / 2) ** 2 < (cam.height / 3) ** 2

        def call():
            if kind == "gaze":
                jax.block_until_ready(pg.gaze(erp_dev, cam, mode="bilinear"))
            else:
                jax.block_until_ready(pg.backproject_window(mask, cam, (5952, 11904)).valid)
            return dict(views=1)

        return call

    return [make(c) for c in cameras]


def summarize(rows: list[dict], warmup: int) -> dict:
    first, warm_rows, measured = rows[0], rows[:warmup], rows[warmup:]
    no_compile = [r["seconds"] for r in measured if r["compiles"] == 0]
    return dict(
        first_query_s=first["seconds"],
        first_query_compiles=first["compiles"],
        warmup_compiles=sum(r["compiles"] for r in warm_rows),
        warmup_kernel_compiles=sum(r["kernel_compiles"] for r in warm_rows),
        warmup_s=sum(r["seconds"] for r in warm_rows),
        measured_compiles=sum(r["compiles"] for r in measured),
        measured_kernel_compiles=sum(r["kernel_compiles"] for r in measured),
        measured_compile_s=sum(r["compile_seconds"] for r in measured),
        measured_queries_that_compiled=sum(r["compiles"] > 0 for r in measured),
        measured_median_s=statistics.median(r["seconds"] for r in measured),
        measured_total_s=sum(r["seconds"] for r in measured),
        warm_median_s=statistics.median(no_compile) if no_compile else float("nan"),
        views=[r.get("views") for r in rows],
    )


def run_child(kind: str, args) -> dict:
    """One workload in this (fresh) process."""
    from _queries import random_answers

    if kind == "pipeline":
        calls = pipeline_calls(str(args.jpeg), random_answers(np.random.default_rng(args.seed), args.warmup + args.queries))
    else:
        calls = geometry_calls(kind, random_cameras(np.random.default_rng(args.seed + 1), args.warmup + args.queries))
    rows = run_sequence(calls)
    summary = summarize(rows, args.warmup)
    summary["persistent_cache_hits"] = _COMPILES.get("hits", 0)
    return dict(summary=summary, rows=rows, kernel_cache_sizes=kernel_cache_sizes())


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--queries", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", choices=WORKLOADS, action="append")
    ap.add_argument("--child", choices=WORKLOADS, help=argparse.SUPPRESS)
    ap.add_argument("--jpeg", type=Path, default=Path(tempfile.gettempdir()) / "panogeo_bench_12k.jpg")
    ap.add_argument("--json", type=Path, help="also write the raw rows here")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--compilation-cache", type=Path, help="the children use JAX's persistent compilation cache in this folder")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "RESULTS.md")
    args = ap.parse_args(argv)
    if args.child:
        if args.compilation_cache:
            import panogeo as pg

            pg.enable_compilation_cache(args.compilation_cache)
        print(json.dumps(run_child(args.child, args)))
        return
    if "pipeline" in (args.only or WORKLOADS) and not args.jpeg.is_file():
        from _queries import make_jpeg

        make_jpeg(args.jpeg)
    results = {}
    for kind in args.only or WORKLOADS:
        # A fresh process per workload: its first query pays every compile it needs.
        cmd = [sys.executable, __file__, "--child", kind, "--warmup", str(args.warmup), "--queries", str(args.queries),
               "--seed", str(args.seed), "--jpeg", str(args.jpeg)] + (["--compilation-cache", str(args.compilation_cache)] if args.compilation_cache else [])
        out = subprocess.run(cmd, capture_output=True, text=True, check=True)
        results[kind] = json.loads(out.stdout.strip().splitlines()[-1])
        print(kind, json.dumps(results[kind]["summary"]), json.dumps(results[kind]["kernel_cache_sizes"]), flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    if args.no_write:
        return
    lines = [MARKER, f"## Compiles over distinct queries ({args.warmup} warm-up, then {args.queries} measured; seed {args.seed})", "",
             "Generated by `benchmarks/compile_counts.py`, one fresh process per workload. Compiles: every XLA backend "
             "compile in the process (kernels and eager ops); kernel compiles: new entries in the jit caches of panogeo's "
             "jitted functions. Cold: the first query (all its compiles included); warm median: the measured queries "
             "that compiled nothing.", "",
             "| workload | cold: first query s (compiles) | warm-up compiles (kernel) | measured compiles (kernel) | measured queries that compiled | measured median s | warm median s |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for kind in WORKLOADS:
        if kind in results:
            r = results[kind]["summary"]
            lines.append(f"| {kind} | {r['first_query_s']:.2f} ({r['first_query_compiles']}) | {r['warmup_compiles']} ({r['warmup_kernel_compiles']}) | "
                         f"{r['measured_compiles']} ({r['measured_kernel_compiles']}) | {r['measured_queries_that_compiled']} | "
                         f"{r['measured_median_s']:.3f} | {r['warm_median_s']:.3f} |")
    section = "\n".join(lines) + "\n"
    from _results import replace_section

    replace_section(args.out, MARKER, section)
    print(section)


if __name__ == "__main__":
    main()
