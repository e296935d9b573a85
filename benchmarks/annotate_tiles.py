"""Tile serving of `pap annotate` under concurrency: 20 clients over 3 panoramas against 20 clients on one.

A server process (``create_app`` under uvicorn on 127.0.0.1, the model-free fill segmenter) serves a dataset of
generated 4096x2048 JPEG panoramas (4 pyramid levels, 43 tiles each). 20 client threads (httpx, one connection
each) request tiles as a viewer does, each client on one panorama (client i on panorama i % P): a random level
(the coarse levels more often, as zooming starts at Fit) and a random tile of it, ``--requests`` each. The server
starts cold (nothing decoded), so the rate includes decoding each level once. Reported: tiles per second over the
run, and the p50 and p99 latency of a request.

    python benchmarks/annotate_tiles.py                      # this checkout: P = 1 and P = 3
    python benchmarks/annotate_tiles.py --label before --pythonpath DIR   # the server from another checkout in DIR

Everything talks to 127.0.0.1. Each run is bounded: ``--requests`` per client and ``--max-seconds`` in all.
Rows are appended to benchmarks/annotate_tiles.json.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SIZE = (2048, 4096)  # H, W
CLIENTS = 20


def _make_dataset(root: Path, n: int) -> None:
    import cv2

    rng = np.random.default_rng(0)
    for i in range(n):
        folder = root / "office" / f"room{i}"
        (folder / "thing").mkdir(parents=True, exist_ok=True)
        small = rng.integers(0, 255, (SIZE[0] // 32, SIZE[1] // 32, 3), dtype=np.uint8)
        img = cv2.resize(small, SIZE[::-1], interpolation=cv2.INTER_CUBIC)  # smooth: a photo-like JPEG size
        cv2.imwrite(str(folder / f"room{i}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        m = np.zeros(SIZE, np.uint8)
        m[900:1100, 1000:1400] = 255
        cv2.imwrite(str(folder / "thing" / "mask.png"), m)
        (folder / "thing" / "affordance_question.txt").write_text("Where is the thing?\n")


def _serve(dataset: str, port: int, token: str) -> None:
    """The server process: the app of whichever checkout is on sys.path."""
    import inspect

    import uvicorn

    from pap_agent.datatools.annotate.fill import FillSegmenter
    from pap_agent.datatools.annotate.server import create_app

    kw = dict(segmenter=FillSegmenter(), user="bench")
    if "token" in inspect.signature(create_app).parameters:
        kw["token"] = token
    app = create_app(dataset, **kw)
    uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning")).run()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _levels(w: int, h: int, tile: int = 512) -> list[tuple[int, int]]:
    out, k = [], 0
    while True:
        lw, lh = -(-w // 2**k), -(-h // 2**k)
        out.append((-(-lw // tile), -(-lh // tile)))
        if max(lw, lh) <= tile:
            return out
        k += 1


def run(n_panoramas: int, requests: int, max_seconds: float, pythonpath: str | None) -> dict:
    import httpx

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "dataset"
        _make_dataset(root, 3)
        port, token = _free_port(), "bench-token"
        env = dict(os.environ, PYTHONPATH=pythonpath or str(HERE.parent))
        code = f"import sys; sys.path.insert(0, {str(HERE)!r}); from annotate_tiles import _serve; _serve({str(root)!r}, {port}, {token!r})"
        proc = subprocess.Popen([sys.executable, "-c", code], env=env, cwd=tmp)
        url = f"http://127.0.0.1:{port}"
        headers = {"X-Token": token}
        try:
            for _ in range(600):
                try:
                    items = httpx.get(url + "/api/items", headers=headers, timeout=5).json()["items"]
                    break
                except (httpx.TransportError, ValueError, KeyError):
                    time.sleep(0.1)
            else:
                raise RuntimeError("the server did not start")
            ids = [r["id"] for r in sorted(items, key=lambda r: r["scene_id"])][:n_panoramas]
            grid = _levels(SIZE[1], SIZE[0])
            weights = np.array([1, 2, 4, 8], float)[: len(grid)][::-1]  # level 0 (full resolution) least often
            weights /= weights.sum()
            lat, errors, stop = [], [], time.monotonic() + max_seconds
            lock = threading.Lock()
            barrier = threading.Barrier(CLIENTS + 1)

            def client(i: int) -> None:
                rng = np.random.default_rng(i)
                item = ids[i % len(ids)]
                mine = []
                with httpx.Client(base_url=url, headers=headers, timeout=120) as c:
                    barrier.wait()
                    for _ in range(requests):
                        if time.monotonic() > stop:
                            break
                        k = int(rng.choice(len(grid), p=weights))
                        tx, ty = int(rng.integers(grid[k][0])), int(rng.integers(grid[k][1]))
                        t0 = time.perf_counter()
                        r = c.get(f"/api/items/{item}/tiles/{k}/{tx}_{ty}.jpg")
                        mine.append(time.perf_counter() - t0)
                        if r.status_code != 200:
                            errors.append(r.status_code)
                with lock:
                    lat.extend(mine)

            threads = [threading.Thread(target=client, args=(i,)) for i in range(CLIENTS)]
            [t.start() for t in threads]
            barrier.wait()
            t0 = time.perf_counter()
            [t.join() for t in threads]
            wall = time.perf_counter() - t0
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    a = np.array(lat)
    return dict(panoramas=n_panoramas, clients=CLIENTS, tiles=len(a), errors=len(errors), wall_s=round(wall, 2), tiles_per_s=round(len(a) / wall, 1),
                p50_ms=round(1000 * float(np.percentile(a, 50)), 1), p99_ms=round(1000 * float(np.percentile(a, 99)), 1), load=round(os.getloadavg()[0], 1))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--requests", type=int, default=30, help="requests per client (default 30: 600 per run)")
    p.add_argument("--max-seconds", type=float, default=120.0, help="a run stops after this long (default 120)")
    p.add_argument("--label", default="now", help="row label (default: now)")
    p.add_argument("--pythonpath", help="serve the pap_agent found here (another checkout) instead of this one")
    args = p.parse_args()
    rows = []
    for n in (1, 3):
        row = dict(label=args.label, **run(n, args.requests, args.max_seconds, args.pythonpath))
        print(json.dumps(row), flush=True)
        rows.append(row)
    out = HERE / "annotate_tiles.json"
    old = json.loads(out.read_text()) if out.is_file() else []
    out.write_text(json.dumps(old + rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
