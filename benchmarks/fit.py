"""panogeo.fit_camera and panogeo.upright on the real fixture panoramas (issue 28): prints markdown tables.

Photos: 640x480 views of the fixtures at random cameras (yaw any, pitch -25..10, roll -8..8, fov_x
55..95 degrees), then another camera's gamma, gain, white balance, noise and JPEG. Each is placed
from an init off by up to 10 degrees in yaw, 8 in pitch, 5 in roll and 10 % in FoV, from no init,
and by a classical baseline (SIFT + RANSAC homography between the photo and the view at the init,
rotation and focal length from the homography). Success: rotation error at most 0.1 degree and
FoV error at most 0.3 degree. Times are after each path's first (compiling) call, which is timed
apart. Upright: known tilts of the fixtures undone, measured against the fixture's own alignment,
and the median deviation from vertical of near-vertical segments in the four side views.

    python benchmarks/fit.py [--photos 12] [--seed 0]

Needs the ``fit`` extra and ../shared/fixtures (skips cleanly when absent).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
FIXTURES = ROOT.parent / "shared" / "fixtures"
PANORAMAS = ["park_5376x2688.jpg", "pap_demo_wild.jpg", "pap_demo_classroom.png", "pap_demo_lib.jpg"]
INDOOR = {"pap_demo_classroom.png", "pap_demo_lib.jpg"}
UPRIGHT_PANORAMAS = PANORAMAS + ["street_6656x3328.jpg"]


def _load(cv2, name: str, width: int) -> np.ndarray:
    img = cv2.imread(str(FIXTURES / name), cv2.IMREAD_COLOR)[..., ::-1]
    return np.ascontiguousarray(cv2.resize(img, (width, width // 2), interpolation=cv2.INTER_AREA))


def _photometric(cv2, view: np.ndarray, rng) -> np.ndarray:
    x = view.astype(np.float32) / 255
    x = x ** rng.uniform(0.7, 1.4) * rng.uniform(0.7, 1.2) * rng.uniform(0.85, 1.15, 3).astype(np.float32)
    x = np.clip(x * 255 + rng.normal(0, 3, x.shape), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(x[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(60, 90))])
    return np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])


def _rot_err(pg, a, b) -> float:
    r = np.asarray(a.rotation()).T @ np.asarray(b.rotation())
    return math.degrees(math.acos(np.clip((np.trace(r) - 1) / 2, -1, 1)))


def _fov_err(a, b) -> float:
    return abs(math.degrees(float(a.fov_x) - float(b.fov_x)))


def sift_baseline(pg, cv2, photo: np.ndarray, erp: np.ndarray, init):
    """SIFT + RANSAC: homography H from photo pixels to the view at ``init``; for cameras at one centre
    ``F K_v^-1 H K_p F ~ R_v^T R_p`` (F flips y: panogeo's camera y is up, rows grow down)."""
    h, w = photo.shape[:2]
    init = pg.Camera.from_radians(float(init.yaw), float(init.pitch), float(init.roll), float(init.fov_x), width=w, height=h)
    view = np.asarray(pg.gaze(erp, init))
    sift = cv2.SIFT_create()
    g = lambda im: cv2.cvtColor(np.ascontiguousarray(im), cv2.COLOR_RGB2GRAY)  # noqa: E731
    k1, d1 = sift.detectAndCompute(g(photo), None)
    k2, d2 = sift.detectAndCompute(g(view), None)
    if d1 is None or d2 is None or len(k1) < 8 or len(k2) < 8:
        return None
    matches = [m for m, n in cv2.BFMatcher().knnMatch(d1, d2, k=2) if m.distance < 0.75 * n.distance]
    if len(matches) < 8:
        return None
    p = np.float32([k1[m.queryIdx].pt for m in matches])
    q = np.float32([k2[m.trainIdx].pt for m in matches])
    hom, _ = cv2.findHomography(p, q, cv2.RANSAC, 3.0)
    if hom is None:
        return None
    kv = np.asarray(init.intrinsics(), np.float64)
    a = np.linalg.inv(kv) @ hom
    cx, cy = init.cx, init.cy
    f = np.linalg.norm(cx * a[:, 0] + cy * a[:, 1] + a[:, 2]) / math.sqrt(np.linalg.norm(a[:, 0]) * np.linalg.norm(a[:, 1]))
    kp = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
    flip = np.diag([1.0, -1.0, 1.0])
    u, _, vt = np.linalg.svd(flip @ a @ kp @ flip)
    rel = u @ vt
    if np.linalg.det(rel) < 0:
        rel = -rel
    yaw, pitch, roll = pg.ypr_from_rotation(np.asarray(init.rotation()) @ rel)
    fov = 2 * math.atan(w / (2 * f))
    return pg.Camera.from_radians(float(yaw), float(pitch), float(roll), fov, width=w, height=h)


def _side_segments(pg, cv2, erp: np.ndarray, views: int, max_angle: float):
    """The cameras of ``views`` side views (90 degrees, 512 px, every ``360 / views`` degrees of yaw) and, per view, the
    endpoints ``(n, 2, 2)`` (column, row) of its LSD segments 30+ px long within ``max_angle`` degrees of vertical."""
    cams = pg.Camera.from_degrees(np.arange(views) * (360.0 / views), 0.0, 0.0, 90.0, width=512, height=512)
    lsd = cv2.createLineSegmentDetector()
    segments = []
    for v in np.asarray(pg.gaze(erp, cams)):
        lines = lsd.detect(cv2.cvtColor(np.ascontiguousarray(v), cv2.COLOR_RGB2GRAY))[0]
        x = np.zeros((0, 2, 2), np.float32) if lines is None else lines.reshape(-1, 2, 2)  # LSD's float32
        d = x[:, 1] - x[:, 0]
        keep = (np.hypot(d[:, 0], d[:, 1]) >= 30) & (np.degrees(np.arctan2(np.abs(d[:, 0]), np.abs(d[:, 1]))) < max_angle)
        segments.append(x[keep])
    return cams, segments


def _vertical_angles(pg, cv2, erp: np.ndarray) -> np.ndarray:
    """|Angle from vertical| (degrees) of the near-vertical segments (within 20 degrees, 30+ px) in 4 side views."""
    _, segments = _side_segments(pg, cv2, erp, 4, 20.0)
    d = np.concatenate(segments)
    d = d[:, 1] - d[:, 0]
    return np.degrees(np.arctan2(np.abs(d[:, 0]), np.abs(d[:, 1])))


def reference_up(pg, cv2, erp: np.ndarray) -> np.ndarray:
    """A classical reference alignment, written here apart from `upright`: the vertical vanishing point as the least-squares null direction.

    LSD segments (30+ px, within 30 degrees of vertical) in 8 side views of 90 degrees; each
    segment's great-circle normal ``n`` (from its endpoints' rays); the vertical ``v`` minimises
    ``sum(length * (n . v) ** 2)`` (the smallest eigenvector), solved again twice on the segments
    whose great circle passes within 2 degrees of it. What vanishing-point code such as HorizonNet's
    ``pano_lsd_align.py`` does in spirit, without its voting.
    """
    cams, segments = _side_segments(pg, cv2, erp, 8, 30.0)
    rot, f, c = np.asarray(cams.rotation()), float(np.asarray(cams.fx)[0]), cams.cx
    normals, weights = [], []
    for i, x in enumerate(segments):
        x = x.astype(np.float64)
        ray = np.stack([(x[..., 0] - c) / f, -(x[..., 1] - c) / f, np.ones(x.shape[:2])], -1) @ rot[i].T
        n = np.cross(ray[:, 0], ray[:, 1])
        normals.append(n / np.linalg.norm(n, axis=-1, keepdims=True))
        weights.append(np.hypot(*(x[:, 1] - x[:, 0]).T))
    n, wt = np.concatenate(normals), np.concatenate(weights)
    use = np.ones(len(n), bool)
    for _ in range(3):
        m = (n[use] * wt[use, None]).T @ n[use]
        up = np.linalg.eigh(m)[1][:, 0]
        up = up if up[1] > 0 else -up
        use = np.abs(n @ up) < math.sin(math.radians(2.0))
    return up


def _median(a: np.ndarray) -> float:
    return float(np.median(a)) if a.size else float("nan")


def _plot(path: Path, groups: dict) -> None:
    """Histograms of the segments' angles from vertical before and after `upright`, one panel per group (no pixels of the panoramas)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 3.2), squeeze=False)
    bins = np.linspace(0, 20, 41)
    for ax, (title, (before, after)) in zip(axes[0], groups.items(), strict=True):
        ax.hist(before, bins, alpha=0.55, color="tab:red", label=f"before (median {_median(before):.1f} deg)")
        ax.hist(after, bins, alpha=0.55, color="tab:blue", label=f"after upright (median {_median(after):.1f} deg)")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("near-vertical segment: angle from vertical (deg)")
        ax.set_ylabel("segments")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"\nwrote {path}")


def _deg(a, b) -> float:
    return math.degrees(math.acos(float(np.clip(np.dot(a, b), -1.0, 1.0))))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--photos", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-upright", action="store_true")
    ap.add_argument("--plot", type=Path, help="write the before/after histogram of near-vertical segments here (PNG)")
    args = ap.parse_args()
    try:
        import cv2

        import panogeo as pg
        import optimistix  # noqa: F401
    except ImportError as e:
        print(f"skipped: needs the 'fit' extra ({e})")
        return 0
    if not all((FIXTURES / n).is_file() for n in PANORAMAS):
        print(f"skipped: fixtures absent ({FIXTURES})")
        return 0
    rng = np.random.default_rng(args.seed)
    # Photos are rendered from a 4096-wide panorama (finer than a 640-wide 55-degree view needs);
    # the fits get it at 2048 wide (their finest level uses no more).
    src = {n: _load(cv2, n, 4096) for n in PANORAMAS}
    erps = {n: np.ascontiguousarray(cv2.resize(src[n], (2048, 1024), interpolation=cv2.INTER_AREA)) for n in PANORAMAS}
    cases = []
    for i in range(args.photos):
        name = PANORAMAS[i % len(PANORAMAS)]
        yaw, pitch, roll, fov = rng.uniform(-180, 180), rng.uniform(-25, 10), rng.uniform(-8, 8), rng.uniform(55, 95)
        cam = pg.Camera.from_degrees(yaw, pitch, roll, fov, width=640, height=480)
        photo = _photometric(cv2, np.asarray(pg.gaze(src[name], cam)), rng)
        d = rng.uniform(-1, 1, 4)
        init = pg.Camera.from_degrees(yaw + 10 * d[0], pitch + 8 * d[1], roll + 5 * d[2], fov * (1 + 0.1 * d[3]), width=640, height=480)
        cases.append((name, cam, photo, init))

    # First calls compile (each level once per photo size); timed apart.
    name, cam, photo, init = cases[0]
    t = time.perf_counter()
    pg.fit_camera(photo, erps[name], init)
    compile_init = time.perf_counter() - t
    t = time.perf_counter()
    pg.fit_camera(photo, erps[name], None, fov_range=(45.0, 105.0))
    compile_none = time.perf_counter() - t

    rows = {"fit_camera, init": [], "fit_camera, no init": [], "SIFT + RANSAC, init": []}
    per_photo = []
    for name, cam, photo, init in cases:
        r1 = pg.fit_camera(photo, erps[name], init)
        r2 = pg.fit_camera(photo, erps[name], None, fov_range=(45.0, 105.0))
        t = time.perf_counter()
        s = sift_baseline(pg, cv2, photo, erps[name], init)
        ts = time.perf_counter() - t
        rows["fit_camera, init"].append((_rot_err(pg, r1.camera, cam), _fov_err(r1.camera, cam), r1.seconds))
        rows["fit_camera, no init"].append((_rot_err(pg, r2.camera, cam), _fov_err(r2.camera, cam), r2.seconds))
        rows["SIFT + RANSAC, init"].append((_rot_err(pg, s, cam), _fov_err(s, cam), ts) if s is not None else (float("inf"), float("inf"), ts))
        per_photo.append((name, cam, r1, r2))
        print(f"  {name} yaw {math.degrees(float(cam.yaw)):7.1f} pitch {math.degrees(float(cam.pitch)):6.1f} fov {math.degrees(float(cam.fov_x)):5.1f}:"
              f" init {rows['fit_camera, init'][-1][0]:.3f} deg ({r1.seconds:.2f} s, conf {r1.confidence:.3f}),"
              f" none {rows['fit_camera, no init'][-1][0]:.3f} deg ({r2.seconds:.2f} s, conf {r2.confidence:.3f}),"
              f" sift {rows['SIFT + RANSAC, init'][-1][0]:.3f} deg", flush=True)

    # Photos of another panorama: the confidence a wrong answer gets.
    wrong = []
    for k, (name, cam, photo, init) in enumerate(cases[:4]):
        other = PANORAMAS[(PANORAMAS.index(name) + 1) % len(PANORAMAS)]
        wrong.append(pg.fit_camera(photo, erps[other], None, fov_range=(45.0, 105.0)).confidence)

    print(f"\n### fit_camera: {len(cases)} photos 640x480 of {len(PANORAMAS)} real panoramas (seed {args.seed})\n")
    print("| method | success (rot <= 0.1 deg, fov <= 0.3 deg) | median rot err (deg) | median fov err (deg) | median time (s) | max time (s) |")
    print("|---|---|---|---|---|---|")
    for m, vals in rows.items():
        v = np.array(vals)
        ok = int(np.sum((v[:, 0] <= 0.1) & (v[:, 1] <= 0.3)))
        print(f"| {m} | {ok}/{len(v)} | {np.median(v[:, 0]):.3f} | {np.median(v[:, 1]):.3f} | {np.median(v[:, 2]):.2f} | {np.max(v[:, 2]):.2f} |")
    conf_ok = [r.confidence for _, _, r, _ in per_photo]
    print(f"\nFirst call (compiling): with init {compile_init:.1f} s, without {compile_none:.1f} s.")
    print(f"Confidence (ZNCC) of the fits from an init: {min(conf_ok):.3f} to {max(conf_ok):.3f}; "
          f"of photos fitted into another panorama (no init): {min(wrong):.3f} to {max(wrong):.3f}.")

    if args.skip_upright:
        return 0
    print("\n### upright: known tilts undone (2048x1024 panoramas)\n")
    print("| panorama | scene | own tilt found (deg) | tilt (pitch, roll) | error vs own alignment (deg) | vertical deviation before -> after (deg) | after the reference alignment (deg) | confidence | time (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    pg.upright(np.zeros((1024, 2048, 3), np.uint8) + 100)  # compile
    groups = {"indoor, tilted by (15, -10), (-20, 5), (8, 18)": ([], []), "outdoor, the same tilts": ([], []), "as captured (no tilt added)": ([], [])}
    captured = []
    for name in UPRIGHT_PANORAMAS:
        if not (FIXTURES / name).is_file():
            continue
        erp = src[name] if name in src else _load(cv2, name, 4096)
        erp = np.ascontiguousarray(cv2.resize(erp, (2048, 1024), interpolation=cv2.INTER_AREA))
        ref = pg.upright(erp)
        own_before, own_after = _vertical_angles(pg, cv2, erp), _vertical_angles(pg, cv2, np.asarray(pg.rotate_erp(erp, rotation=ref.rotation)))
        classical = reference_up(pg, cv2, erp)
        by_classical = _vertical_angles(pg, cv2, np.asarray(pg.rotate_erp(erp, rotation=pg.upright_rotation(classical))))
        captured.append((name, ref, own_before, own_after, classical, by_classical))
        groups["as captured (no tilt added)"][0].append(own_before)
        groups["as captured (no tilt added)"][1].append(own_after)
        for pitch, roll in [(15.0, -10.0), (-20.0, 5.0), (8.0, 18.0)]:
            tilt = np.asarray(pg.rotation_from_ypr(math.radians(rng.uniform(-180, 180)), math.radians(pitch), math.radians(roll)))
            tilted = np.asarray(pg.rotate_erp(erp, rotation=tilt))
            fit = pg.upright(tilted)
            fixed = np.asarray(pg.rotate_erp(tilted, rotation=fit.rotation))
            a_before, a_after = _vertical_angles(pg, cv2, tilted), _vertical_angles(pg, cv2, fixed)
            before, after = _median(a_before), _median(a_after)
            by_ref = _median(_vertical_angles(pg, cv2, np.asarray(pg.rotate_erp(tilted, rotation=pg.upright_rotation(reference_up(pg, cv2, tilted))))))
            scene = "indoor" if name in INDOOR else "outdoor"
            group = groups[next(k for k in groups if k.startswith(scene))]
            group[0].append(a_before)
            group[1].append(a_after)
            print(f"| {name} | {scene} | {ref.tilt:.2f} | ({pitch:.0f}, {roll:.0f}) | {_deg(tilt @ fit.up, ref.up):.2f} | "
                  f"{before:.2f} -> {after:.2f} | {by_ref:.2f} | {fit.confidence:.3f} | {fit.seconds:.2f} |", flush=True)
    print("\n### upright of the panoramas as captured (their own tilt)\n")
    print("| panorama | scene | tilt found (deg) | confidence | vertical deviation before -> after (deg) | reference alignment: tilt (deg), deviation after | upright vs reference (deg) |")
    print("|---|---|---|---|---|---|---|")
    for name, ref, own_before, own_after, classical, by_classical in captured:
        tilt_c = math.degrees(math.acos(float(np.clip(classical[1], -1, 1))))
        print(f"| {name} | {'indoor' if name in INDOOR else 'outdoor'} | {ref.tilt:.2f} | {ref.confidence:.3f} | "
              f"{_median(own_before):.2f} -> {_median(own_after):.2f} | {tilt_c:.2f}, {_median(by_classical):.2f} | {_deg(ref.up, classical):.2f} |")
    if args.plot:
        _plot(args.plot, {k: (np.concatenate(b) if b else np.zeros(0), np.concatenate(a) if a else np.zeros(0)) for k, (b, a) in groups.items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
