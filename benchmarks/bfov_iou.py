"""panogeo.bfov_iou against a dense count on the sphere, the IoUs 360 detection research uses, a timing and a gradient check.

    python benchmarks/bfov_iou.py [--points 4000000] [--pairs 300] [--write]

- Reference: a Fibonacci lattice of ``--points`` points (equal-area, quasi-uniform),
  counted inside each box in float64; checked first against the analytic solid
  angle ``4 asin(sin(a/2) sin(b/2))``. IoU = count(A and B) / count(A or B).
- Pairs: random centres on the whole sphere (poles included), FoVs 10-120 degrees,
  rolls to 45 degrees, the second box within about one box of the first (so the
  IoUs spread over (0, 1)); plus subsets centred on the seam and at the poles.
- Peers, as AntXinyuan/sph2pob ships them (sphdet/iou/), on the roll-free pairs
  (they are defined for BFoV only, sph2pob README.md:45):
  planar ERP IoU ``naive_iou`` (sph_iou_api.py:181-198 with box_formator.py:64-71,158-162),
  Sph-IoU ``sph_iou_aligned`` (approximate_ious.py:3-27) and FoV-IoU
  ``fov_iou_aligned`` (approximate_ious.py:30-55), each after sph2pob's
  ``jiter_spherical_bboxes`` (sph_iou_api.py:223-239) and the clamp to [0, 1]
  (sph_iou_api.py:150,176).
- Timing: 100,000 pairs under ``jax.jit`` (float32), median of 5 after a warm-up;
  wall and process CPU time (this machine's 2 cores are shared).
- Gradient: ``jax.grad`` of the IoU against central differences.

``--write`` puts the numbers into benchmarks/RESULTS.md (section ``<!-- bfov -->``).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import panogeo as pg  # noqa: E402
from panogeo.conventions import rotation_from_ypr  # noqa: E402

MARKER = "<!-- bfov -->"


# ---------------------------------------------------------------------------
# Reference: a dense count on the sphere
# ---------------------------------------------------------------------------


def fibonacci_lattice(n: int) -> np.ndarray:
    """``(n, 3)`` float64 unit vectors of the Fibonacci lattice (each stands for ``4 pi / n`` steradians)."""
    return pg.fibonacci_directions(n)


def inside(points: np.ndarray, box) -> np.ndarray:
    """Which points lie in the box ``(lon, lat, fov_x, fov_y[, roll])`` (degrees): the camera footprint, float64."""
    b = np.asarray(box, np.float64)
    roll = b[4] if b.shape[0] == 5 else 0.0
    r = rotation_from_ypr(*np.deg2rad([b[0], b[1], roll]))
    cam = points @ r  # R^T d for every row d
    hx, hy = np.deg2rad(b[2]) / 2, np.deg2rad(b[3]) / 2
    x, y, z = cam[:, 0], cam[:, 1], cam[:, 2]
    return (z > 0) & (np.abs(x) * np.cos(hx) <= z * np.sin(hx)) & (np.abs(y) * np.cos(hy) <= z * np.sin(hy))


def _band(points: np.ndarray, boxes) -> np.ndarray:
    """The lattice's points in the latitude band that holds the boxes (its rows are sorted by ``y``: a slice)."""
    n = len(points)
    lo, hi = 1.0, -1.0
    for box in boxes:
        hx, hy = np.deg2rad(box[2]) / 2, np.deg2rad(box[3]) / 2
        radius = math.acos(1 / math.sqrt(1 + math.tan(hx) ** 2 + math.tan(hy) ** 2))  # centre to corner
        lat = math.radians(box[1])
        lo, hi = min(lo, math.sin(max(lat - radius, -math.pi / 2))), max(hi, math.sin(min(lat + radius, math.pi / 2)))
    i0 = max(int((1 - hi) * n / 2) - 2, 0)
    i1 = min(int((1 - lo) * n / 2) + 2, n)
    return points[i0:i1]


def counted_iou(points: np.ndarray, a, b) -> float:
    points = _band(points, (a, b))
    ia, ib = inside(points, a), inside(points, b)
    union = np.count_nonzero(ia | ib)
    return np.count_nonzero(ia & ib) / union if union else 0.0


# ---------------------------------------------------------------------------
# Peers as published (AntXinyuan/sph2pob, sphdet/iou/)
# ---------------------------------------------------------------------------


def _jitter(b1: np.ndarray, b2: np.ndarray):
    """sph_iou_api.py:223-239 (``jiter_spherical_bboxes``), on sph2pob boxes (theta, phi, alpha, beta) in degrees."""
    b1, b2 = b1.copy(), b2.copy()
    eps = 1e-4 * 1.2345678
    similar = (np.abs(b1 - b2) < eps).any(axis=1)
    b1[similar] -= 2 * eps
    b2[similar] += eps
    pi = 180
    b1[:, 0] = np.clip(b1[:, 0], 2 * eps, 2 * pi - eps)
    b1[:, 1:4] = np.clip(b1[:, 1:4], 2 * eps, pi - eps)
    b2[:, 0] = np.clip(b2[:, 0], eps, 2 * pi - 2 * eps)
    b2[:, 1:4] = np.clip(b2[:, 1:4], eps, pi - 2 * eps)
    return b1, b2


def _standardize(g: np.ndarray, p: np.ndarray):
    """approximate_ious.py:60-81: shift both thetas by 180 where they are more than 180 apart."""
    g, p = g.copy(), p.copy()
    move = np.abs(g[:, 0] - p[:, 0]) > 180
    g[move, 0] = (g[move, 0] + 180) % 360
    p[move, 0] = (p[move, 0] + 180) % 360
    return g, p


def _radians(b: np.ndarray) -> np.ndarray:
    """approximate_ious.py:83-100 (``angle2radian``, mode 'convention'): theta - pi, pi/2 - phi."""
    r = np.deg2rad(b)
    r[:, 0] -= math.pi
    r[:, 1] = math.pi / 2 - r[:, 1]
    return r


def sph_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sph-IoU as sph2pob ships it (approximate_ious.py:3-27; sph_iou_api.py:129-150), panogeo boxes ``(N, 4)`` in degrees."""
    g, p = _jitter(pg.to_sph2pob(a[:, :4]), pg.to_sph2pob(b[:, :4]))
    g, p = _standardize(g, p)
    g, p = _radians(g), _radians(p)
    tmin = np.maximum(g[:, 0] - g[:, 2] / 2, p[:, 0] - p[:, 2] / 2)
    tmax = np.minimum(g[:, 0] + g[:, 2] / 2, p[:, 0] + p[:, 2] / 2)
    pmin = np.maximum(g[:, 1] - g[:, 3] / 2, p[:, 1] - p[:, 3] / 2)
    pmax = np.minimum(g[:, 1] + g[:, 3] / 2, p[:, 1] + p[:, 3] / 2)
    inter = np.clip(tmax - tmin, 0, None) * np.clip(pmax - pmin, 0, None)
    union = g[:, 2] * g[:, 3] + p[:, 2] * p[:, 3] - inter
    return np.clip(inter / (union + 1e-8), 0, 1)


def fov_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """FoV-IoU as sph2pob ships it (approximate_ious.py:30-55; sph_iou_api.py:155-176)."""
    g, p = _jitter(pg.to_sph2pob(a[:, :4]), pg.to_sph2pob(b[:, :4]))
    g, p = _standardize(g, p)
    g, p = _radians(g), _radians(p)
    delta = (p[:, 0] - g[:, 0]) * np.cos((g[:, 1] + p[:, 1]) / 2)
    tmin = np.maximum(-g[:, 2] / 2, delta - p[:, 2] / 2)
    tmax = np.minimum(g[:, 2] / 2, delta + p[:, 2] / 2)
    pmin = np.maximum(g[:, 1] - g[:, 3] / 2, p[:, 1] - p[:, 3] / 2)
    pmax = np.minimum(g[:, 1] + g[:, 3] / 2, p[:, 1] + p[:, 3] / 2)
    inter = np.clip(tmax - tmin, 0, None) * np.clip(pmax - pmin, 0, None)
    union = g[:, 2] * g[:, 3] + p[:, 2] * p[:, 3] - inter
    return np.clip(inter / (union + 1e-8), 0, 1)


def planar_iou(a: np.ndarray, b: np.ndarray, hw=(512, 1024)) -> np.ndarray:
    """``naive_iou`` (sph_iou_api.py:181-198): the FoVs as ERP pixel extents (box_formator.py:64-71), planar IoU, no seam."""
    def xyxy(boxes):
        s = pg.to_sph2pob(boxes[:, :4])
        x, y = s[:, 0] / 360 * hw[1], s[:, 1] / 180 * hw[0]
        w, h = s[:, 2] / 360 * hw[1], s[:, 3] / 180 * hw[0]
        return x - w / 2, y - h / 2, x + w / 2, y + h / 2

    ax1, ay1, ax2, ay2 = xyxy(a)
    bx1, by1, bx2, by2 = xyxy(b)
    iw = np.clip(np.minimum(ax2, bx2) - np.maximum(ax1, bx1), 0, None)
    ih = np.clip(np.minimum(ay2, by2) - np.maximum(ay1, by1), 0, None)
    inter = iw * ih
    union = (ax2 - ax1) * (ay2 - ay1) + (bx2 - bx1) * (by2 - by1) - inter
    return inter / np.maximum(union, 1e-6)


# ---------------------------------------------------------------------------
# Pairs
# ---------------------------------------------------------------------------


def random_pairs(rng: np.random.Generator, n: int, *, lon=None, lat=None, roll: float = 45.0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` pairs: A anywhere (or at the given lon/lat), B within about one box of A, FoVs 10-120, rolls to ``roll``."""
    lon_a = rng.uniform(-180, 180, n) if lon is None else np.full(n, float(lon))
    lat_a = np.rad2deg(np.arcsin(rng.uniform(-1, 1, n))) if lat is None else np.full(n, float(lat))
    fa, fb = rng.uniform(10, 120, (n, 2)), rng.uniform(10, 120, (n, 2))
    a = np.stack([lon_a, lat_a, fa[:, 0], fa[:, 1], rng.uniform(-roll, roll, n)], -1)
    # B's centre: A's camera turned by up to about half the FoVs (through the pole when A is near it).
    off = rng.uniform(-0.6, 0.6, (n, 2)) * (fa + fb) / 2
    cam = pg.Camera.from_degrees(a[:, 0], a[:, 1], a[:, 4], a[:, 2], a[:, 3])
    local = np.stack([np.tan(np.deg2rad(np.clip(off[:, 0], -80, 80))), np.tan(np.deg2rad(np.clip(off[:, 1], -80, 80))), np.ones(n)], -1)
    d = np.einsum("nij,nj->ni", np.asarray(cam.rotation()), local)
    lon_b, lat_b = np.rad2deg(pg.vec_to_lonlat(d))
    b = np.stack([lon_b, lat_b, fb[:, 0], fb[:, 1], rng.uniform(-roll, roll, n)], -1)
    return a, b


# ---------------------------------------------------------------------------
# Run
# ---------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=4_000_000)
    ap.add_argument("--pairs", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    pts = fibonacci_lattice(args.points)
    lines = []

    # 1. The lattice against the analytic solid angle.
    boxes = np.array([[0, 0, 10, 10], [30, 80, 60, 20], [-170, -45, 120, 90], [90, 0, 170, 170], [0, 90, 45, 45]], float)
    rel = [abs(np.count_nonzero(inside(_band(pts, [bx]), bx)) * 4 * math.pi / len(pts) / float(pg.bfov_solid_angle(bx)) - 1) for bx in boxes]
    lines.append(f"Fibonacci lattice of {len(pts):,} points against `4 asin(sin(a/2) sin(b/2))` on {len(boxes)} boxes "
                 f"(10x10 to 170x170 degrees, one on the pole): largest relative error {max(rel):.1e}.")

    # 2. Random pairs against the count; the peers on the roll-free pairs.
    sets = {"anywhere, rolls to 45": random_pairs(rng, args.pairs), "anywhere, no roll": random_pairs(rng, args.pairs, roll=0.0),
            "on the seam (A at lon 180), rolls to 45": random_pairs(rng, args.pairs // 3, lon=180.0),
            "at a pole (A at lat 85), rolls to 45": random_pairs(rng, args.pairs // 3, lat=85.0),
            "on the seam, no roll": random_pairs(rng, args.pairs // 3, lon=180.0, roll=0.0),
            "near a pole (A at lat 70), no roll": random_pairs(rng, args.pairs // 3, lat=70.0, roll=0.0)}
    iou = jax.jit(pg.bfov_iou)
    rows = ["| pairs | n | mean count IoU | exact: max abs error | planar ERP: mean / max | Sph-IoU: mean / max | FoV-IoU: mean / max |", "|---|---|---|---|---|---|---|"]
    worst = 0.0
    for name, (a, b) in sets.items():
        ref = np.array([counted_iou(pts, x, y) for x, y in zip(a, b)])
        ex = np.asarray(iou(jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32)), np.float64)
        err = np.abs(ex - ref)
        worst = max(worst, err.max())
        peer = "| - | - | - |"
        if "no roll" in name:
            cols = [np.abs(f(a[:, :4], b[:, :4]) - ex) for f in (planar_iou, sph_iou, fov_iou)]
            peer = "| " + " | ".join(f"{c.mean():.3f} / {c.max():.3f}" for c in cols) + " |"
        rows.append(f"| {name} | {len(a)} | {ref.mean():.3f} | {err.max():.4f} {peer}")
        print(rows[-1], flush=True)
    lines.append("")
    lines.append("Exact IoU (`pg.bfov_iou`, float32) against the count, and each peer's |IoU - exact| (peers only where "
                 "they are defined, without roll):")
    lines.append("")
    lines += rows
    lines.append("")
    lines.append(f"Largest |exact - count| over all {sum(len(a) for a, _ in sets.values())} pairs: {worst:.4f}.")

    # 3. Timing.
    n = 100_000
    a, b = random_pairs(rng, n)
    a, b = jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32)
    jax.block_until_ready(iou(a, b))
    walls, cpus = [], []
    for _ in range(5):
        t, c = time.perf_counter(), time.process_time()
        jax.block_until_ready(iou(a, b))
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    load = os.getloadavg()[0]
    lines.append("")
    lines.append(f"100,000 pairs under `jax.jit` (float32, {jax.devices()[0].platform}): median wall {np.median(walls):.3f} s, "
                 f"median process CPU {np.median(cpus):.3f} s (2 cores; load average {load:.1f} during the run, so the wall "
                 "time includes waiting for other sessions' work).")

    # 4. Gradient against central differences.
    ga, gb = random_pairs(rng, 50)
    keep = np.array([0.05 < counted_iou(pts, x, y) < 0.95 for x, y in zip(ga, gb)])
    ga, gb = jnp.asarray(ga[keep], jnp.float32), jnp.asarray(gb[keep], jnp.float32)
    grad = jax.vmap(jax.grad(pg.bfov_iou))(ga, gb)
    h = 0.01
    fd = np.stack([(np.asarray(pg.bfov_iou(ga + h * e, gb), np.float64) - np.asarray(pg.bfov_iou(ga - h * e, gb), np.float64)) / (2 * h) for e in np.eye(5, dtype=np.float32)], -1)
    gerr = np.abs(np.asarray(grad, np.float64) - fd).max()
    lines.append("")
    lines.append(f"Gradient (`jax.grad`, per degree) against central differences (step {h} degree) on {int(keep.sum())} pairs with IoU in "
                 f"(0.05, 0.95): largest difference {gerr:.1e} (largest gradient {np.abs(fd).max():.3f}).")

    text = "\n".join(lines)
    print(text)
    if args.write:
        from benchmarks._results import replace_section

        section = f"{MARKER}\n## Spherical boxes: exact BFoV IoU (`benchmarks/bfov_iou.py`)\n\n{text}\n"
        replace_section(Path(__file__).with_name("RESULTS.md"), MARKER, section)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
