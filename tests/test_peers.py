"""Camera constructors from the peers' arguments, tested against the installed peers over 50 seeded random cameras each.

``pytest tests/test_peers.py -s | grep measured`` prints the residuals docs/interop.md states.
"""

import math

import jax
import numpy as np
import pytest

import panogeo as pg
from panogeo import conventions as C
from panogeo import peers

ERP_HW = (128, 256)
N_CAMERAS = 50


def _smooth_erp(seed=0):
    """A smooth RGB panorama, continuous across the seam and the poles (a sum of plane waves on the sphere)."""
    rng = np.random.default_rng(seed)
    d = np.asarray(pg.lonlat_to_vec(*pg.erp_grid_lonlat(ERP_HW)))
    k, phase = rng.normal(size=(6, 3)) * 4, rng.uniform(0, 2 * np.pi, 6)
    f = sum(np.cos(d @ k[i] + phase[i]) for i in range(6))
    f = (f - f.min()) / (f.max() - f.min())
    return np.round(np.stack([f, f[::-1], 1 - f], -1) * 255).astype(np.uint8)


def _random_views(seed, hw):
    """50 (fov_deg, yaw_deg, pitch_deg, roll_deg, hw) covering the poles, the seam and every roll.

    One view size per test (each test a different one, odd and even, wide and tall), so panogeo renders
    the 50 views in one batched call.
    """
    rng = np.random.default_rng(seed)
    return [(float(rng.uniform(30, 120)), float(rng.uniform(-180, 180)), float(rng.uniform(-90, 90)), float(rng.uniform(-180, 180)), hw)
            for _ in range(N_CAMERAS)]


def _wrap_du(a, b, width):
    d = np.abs(np.asarray(a, np.float64) - b) % width
    return np.minimum(d, width - d)


def _coordinate_erp():
    """float64 ERP whose pixels hold their own coordinates: (cos, sin) of the column angle (seam-continuous) and the row."""
    rows, cols = np.mgrid[0 : ERP_HW[0], 0 : ERP_HW[1]].astype(np.float64)
    a = cols * 2 * np.pi / ERP_HW[1]
    return np.stack([np.cos(a), np.sin(a), rows], -1)


def _decode_u(view):
    return (np.arctan2(view[..., 1], view[..., 0]) * ERP_HW[1] / (2 * np.pi)) % ERP_HW[1]


# ---------------------------------------------------------------------------
# py360convert
# ---------------------------------------------------------------------------


def test_py360convert_views_equal_over_random_cameras():
    py360convert = pytest.importorskip("py360convert")
    py360_utils = pytest.importorskip("py360convert.utils")
    erp, coords = _smooth_erp(), _coordinate_erp()
    worst_grey, worst_map, worst_pos = 0, 0.0, 0.0
    views = _random_views(1, (37, 52))
    cams = pg.Camera.stack([pg.Camera.from_py360convert(fov, yaw, pitch, hw, roll) for fov, yaw, pitch, roll, hw in views])
    all_mine, (all_u, all_v) = pg.gaze(erp, cams).astype(int), pg.gaze_coordinates(cams, ERP_HW)
    for i, (fov, yaw, pitch, roll, hw) in enumerate(views):
        ref = py360convert.e2p(erp, fov, yaw, pitch, hw, roll).astype(int)
        worst_grey = max(worst_grey, int(np.abs(all_mine[i] - ref).max()))
        # The map: py360convert's own functions (float32), with e2p's sign of u.
        xyz = py360_utils.xyzpers(math.radians(fov), math.radians(fov), -math.radians(yaw), math.radians(pitch), hw, math.radians(roll))
        ref_u, ref_v = (a[..., 0] for a in py360_utils.uv2coor(*py360_utils.xyz2uv(xyz.astype(np.float64)), *ERP_HW))
        u, v = all_u[i], all_v[i]
        worst_map = max(worst_map, _wrap_du(u, ref_u, ERP_HW[1]).max(), np.abs(np.asarray(v) - ref_v).max())
        # The positions e2p really samples (OpenCV's fixed-point maps), read back from a coordinate image.
        got = py360convert.e2p(coords, fov, yaw, pitch, hw, roll)
        inner = (ref_v > 0) & (ref_v < ERP_HW[0] - 1)  # the coordinate image jumps across the poles
        worst_pos = max(worst_pos, _wrap_du(_decode_u(got), ref_u, ERP_HW[1])[inner].max(), np.abs(got[..., 2] - ref_v)[inner].max())
    print(f"measured py360convert: max |view difference| {worst_grey} grey level(s) over {N_CAMERAS} cameras (uint8, bilinear); "
          f"map {worst_map:.1e} px; sampled positions {worst_pos:.4f} px (cv2.convertMaps, 1/32 px)")
    assert worst_grey <= 1
    assert worst_map < 5e-3  # py360convert computes its map in float32
    assert worst_pos <= 1 / 32 + 1e-3


def test_py360convert_inverse_round_trips_and_serves_any_convention():
    py360convert = pytest.importorskip("py360convert")
    kw = dict(fov_deg=(70.0, 50.0), u_deg=-120.0, v_deg=35.0, out_hw=(40, 60), in_rot_deg=12.0)
    back = pg.Camera.from_py360convert(**kw).to_py360convert()
    assert back["out_hw"] == kw["out_hw"]
    np.testing.assert_allclose([*back["fov_deg"], back["u_deg"], back["v_deg"], back["in_rot_deg"]], [70, 50, -120, 35, 12], atol=1e-9)
    # An "edges" camera (panogeo's default) still has its py360convert arguments: the same focal length.
    erp = _smooth_erp()
    cam = pg.Camera.from_degrees(40.0, -20.0, 5.0, 80.0, width=48, height=32)
    k = cam.to_py360convert()
    assert k["fov_deg"][0] > 80.0 - 80.0 / 48 * 1.5 and k["fov_deg"][0] < 80.0
    diff = np.abs(py360convert.e2p(erp, **k).astype(int) - pg.gaze(erp, cam).astype(int))
    assert diff.max() <= 1
    batch = pg.Camera.from_py360convert(90.0, np.array([0.0, 90.0]), 0.0, (8, 8)).to_py360convert()
    np.testing.assert_allclose(batch["u_deg"], [0.0, 90.0])


# ---------------------------------------------------------------------------
# pytorch360convert
# ---------------------------------------------------------------------------


def test_pytorch360convert_views_equal_away_from_its_clamped_seam_and_poles():
    torch = pytest.importorskip("torch")
    p360 = pytest.importorskip("pytorch360convert")
    p360_impl = pytest.importorskip("pytorch360convert.pytorch360convert")
    erp = _smooth_erp().astype(np.float32)  # pytorch360convert does not take uint8
    H, W = ERP_HW
    worst_ok, worst_defect, worst_map, n_defect = 0.0, 0.0, 0.0, 0
    views = _random_views(2, (48, 33))
    cams = pg.Camera.stack([pg.Camera.from_pytorch360convert(fov, yaw, pitch, hw, roll) for fov, yaw, pitch, roll, hw in views])
    all_mine = np.asarray(pg.gaze(erp, cams))
    with jax.enable_x64(True):
        all_u, all_v = (np.asarray(a) for a in pg.gaze_coordinates(cams, ERP_HW))
    for i, (fov, yaw, pitch, roll, hw) in enumerate(views):
        ref = p360.e2p(torch.from_numpy(erp), fov, yaw, pitch, hw, roll, channels_first=False).numpy()
        mine, u, v = all_mine[i], all_u[i], all_v[i]
        xyz = p360_impl.xyzpers(math.radians(fov), math.radians(fov), -math.radians(yaw), math.radians(pitch), hw, math.radians(roll), dtype=torch.float64)
        ref_uv = p360_impl.uv2coor(p360_impl.xyz2uv(xyz), H, W).numpy()
        worst_map = max(worst_map, _wrap_du(u, ref_uv[..., 0], W).max(), np.abs(v - ref_uv[..., 1]).max())
        uw = u % W  # what its grid_sample sees after torch.remainder
        defect = (uw > W - 1) | (v < 0) | (v > H - 1)
        d = np.abs(mine - ref).max(-1)
        worst_ok = max(worst_ok, float(d[~defect].max()))
        if defect.any():
            worst_defect, n_defect = max(worst_defect, float(d[defect].max())), n_defect + int(defect.sum())
    print(f"measured pytorch360convert: max |view difference| {worst_ok:.4f} grey levels away from its defects "
          f"({peers.PYTORCH360CONVERT_DEFECTS}), up to {worst_defect:.1f} on the {n_defect} pixels there; map {worst_map:.1e} px")
    assert worst_ok < 0.01  # float32 arithmetic only
    assert worst_map < 1e-6
    assert n_defect > 0 and worst_defect > 1.0  # the random cameras do meet its seam and poles


def test_pytorch360convert_inverse():
    cam = pg.Camera.from_pytorch360convert(75.0, 10.0, -5.0, (30, 50), 3.0)
    k = cam.to_pytorch360convert()
    assert k["out_hw"] == (30, 50)
    np.testing.assert_allclose([*k["fov_deg"], k["h_deg"], k["v_deg"], k["in_rot_deg"]], [75, 75, 10, -5, 3], atol=1e-9)
    # Its defaults: fov_deg only, h_deg = v_deg = 0, 512x512.
    d = pg.Camera.from_pytorch360convert(90.0)
    assert (d.width, d.height, float(d.yaw), float(d.pitch)) == (512, 512, 0.0, 0.0)


# ---------------------------------------------------------------------------
# equilib
# ---------------------------------------------------------------------------


def _equilib_map_from_panogeo(cam: pg.Camera, hw):
    """equilib's sampling map written with panogeo's primitives and the two named offsets."""
    h, w = hw
    f = C.focal_from_fov(np.asarray(cam.fov_x), w, convention="edges")
    cx, cy = C.axis_center(w) + peers.EQUILIB_VIEW_OFFSET, C.axis_center(h) + peers.EQUILIB_VIEW_OFFSET
    tx, ty = C.unproject(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64), f, f, cx, cy)
    lon, lat = C.vec_to_lonlat(C.plane_rays(cam.rotation(), tx, ty))
    u = (C.lon_to_u(lon, ERP_HW[1]) + peers.EQUILIB_ERP_OFFSET) % ERP_HW[1]
    v = np.clip(C.lat_to_v(lat, ERP_HW[0]) + peers.EQUILIB_ERP_OFFSET, 0, ERP_HW[0] - 1)
    return u, v


def test_equilib_residual_is_named_measured_and_fully_explained():
    equilib = pytest.importorskip("equilib")
    from equilib.equi2pers.numpy import convert_grid, matmul, prep_matrices
    from equilib.numpy_utils import create_rotation_matrices

    erp = _smooth_erp().astype(np.float32)
    chw = np.ascontiguousarray(erp.transpose(2, 0, 1))
    worst_map, worst_explained, direct_mean, direct_max, du_all, dv_all = 0.0, 0.0, [], 0.0, [], []
    views = _random_views(3, (40, 61))
    z_downs = [bool(i % 2) for i in range(len(views))]
    all_rots = [dict(roll=math.radians(roll), pitch=math.radians(pitch), yaw=math.radians(yaw)) for _, yaw, pitch, roll, _ in views]
    cams = pg.Camera.stack([pg.Camera.from_equilib(r, fov_x=v[0], height=v[4][0], width=v[4][1], z_down=z)
                            for r, v, z in zip(all_rots, views, z_downs)])
    maps = [_equilib_map_from_panogeo(cams[i], views[i][4]) for i in range(len(views))]
    explained_all = np.asarray(pg.remap(erp, np.stack([(u + 0.5) % ERP_HW[1] - 0.5 for u, _ in maps]), np.stack([v for _, v in maps])))
    direct_all = np.asarray(pg.gaze(erp, cams))
    pu_all, pv_all = (np.asarray(a) for a in pg.gaze_coordinates(cams, ERP_HW))
    for i, ((fov, yaw, pitch, roll, (h, w)), rots, z_down) in enumerate(zip(views, all_rots, z_downs)):
        ref = equilib.equi2pers(chw, rots, height=h, width=w, fov_x=fov, z_down=z_down).transpose(1, 2, 0)
        # 1. equilib's own map (float64) equals panogeo's rays with equilib's offsets.
        m, G = prep_matrices(h, w, 1, fov, dtype=np.float64)
        grid = convert_grid(matmul(m, G, create_rotation_matrices([rots], z_down=z_down, dtype=np.float64)), *ERP_HW)[0]
        u, v = maps[i]
        worst_map = max(worst_map, _wrap_du(u, grid[1], ERP_HW[1]).max(), np.abs(v - grid[0]).max())
        # 2. Sampling that map with panogeo reproduces equilib's image.
        worst_explained = max(worst_explained, float(np.abs(explained_all[i] - ref).max()))
        # 3. The residual of the camera itself (what from_equilib cannot remove).
        d = np.abs(direct_all[i] - ref)
        direct_mean.append(float(d.mean()))
        direct_max = max(direct_max, float(d.max()))
        pu, pv = pu_all[i], pv_all[i]
        du_all.append(_wrap_du(pu, grid[1], ERP_HW[1]).ravel())
        dv_all.append(np.abs(pv - grid[0]).ravel())
    du, dv = np.concatenate(du_all), np.concatenate(dv_all)
    print(f"measured equilib: views differ by {np.mean(direct_mean):.2f} grey levels on average (max {direct_max:.1f}) on a "
          f"{ERP_HW[0]}x{ERP_HW[1]} smooth panorama; sampled ERP positions differ by {du.mean():.2f} px in u (max {du.max():.2f}) "
          f"and {dv.mean():.2f} px in v (max {dv.max():.2f}); with its offsets the map matches to {worst_map:.1e} px "
          f"and the view to {worst_explained:.1e} grey levels")
    assert worst_map < 1e-6 and worst_explained < 1e-2
    assert 0.5 < np.median(du) < 1.5 and 0.5 < np.median(dv) < 1.5  # about one ERP pixel each way, as named
    assert np.mean(direct_mean) > 1.0  # a real residual: the test would notice if equilib changed its offsets


def test_equilib_rotation_and_round_trip():
    pytest.importorskip("equilib")
    from equilib.numpy_utils import create_rotation_matrix

    # equilib's world frame (forward, right, down) -> panogeo's (right, up, forward).
    q = np.array([[0.0, 1, 0], [0, 0, -1], [1, 0, 0]])
    rng = np.random.default_rng(4)
    for z_down in (False, True):
        for _ in range(10):
            rots = dict(zip(("roll", "pitch", "yaw"), rng.uniform(-3, 3, 3)))
            r_eq = create_rotation_matrix(**rots, z_down=z_down, dtype=np.float64)
            np.testing.assert_allclose(peers.equilib_rotation(rots, z_down=z_down), q @ r_eq @ q.T, atol=1e-12)
            back = pg.Camera.from_equilib(rots, fov_x=70.0, height=30, width=40, z_down=z_down).to_equilib(z_down=z_down)
            assert (back["height"], back["width"], back["z_down"]) == (30, 40, z_down)
            np.testing.assert_allclose([back["fov_x"]] + [back["rots"][k] for k in ("roll", "pitch", "yaw")],
                                       [70.0] + [rots[k] for k in ("roll", "pitch", "yaw")], atol=1e-9)
    # A list of rots is a batch, as in equilib.
    cams = pg.Camera.from_equilib([dict(roll=0.0, pitch=0.1, yaw=0.2), dict(roll=0.0, pitch=0.0, yaw=-0.3)], fov_x=90.0, height=8, width=8)
    assert cams.batch_shape == (2,)
    np.testing.assert_allclose(np.asarray(cams.yaw), [-0.2, 0.3])
    assert len(cams.to_equilib()["rots"]) == 2


def test_peer_arguments_are_checked():
    with pytest.raises(ValueError, match="rots"):
        pg.Camera.from_equilib(dict(yaw=0.0, pitch=0.0), fov_x=90.0, height=8, width=8)
    with pytest.raises(ValueError, match="square pixels"):
        pg.Camera.from_py360convert(90.0, 0.0, 0.0, (32, 64)).to_equilib()
    with pytest.raises(ValueError, match="fov_deg"):
        pg.Camera.from_py360convert((90.0, 60.0, 1.0), 0.0, 0.0, (32, 64))
    with pytest.raises(ValueError, match="out_hw"):
        pg.Camera.from_py360convert(90.0, 0.0, 0.0, (32,))
