"""The public API as a whole (after dm_pix's api_test): keyword-only options, traceable constructors."""

import inspect
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import panogeo as pg

# Parameters with a default that stay positional: they are data (angles, sizes), not options.
POSITIONAL_DATA = {
    "Camera.from_degrees": {"roll", "fov_x", "fov_y"},
    "Camera.from_radians": {"roll", "fov_x", "fov_y"},
    "rotation_from_ypr": {"roll"},
    "rotate_erp": {"yaw", "pitch", "roll"},
    "e2c": {"face_w"},
    "fit_camera": {"init"},  # the signature: fit_camera(photo, erp, init=None, *, ...)
    "enable_compilation_cache": {"path"},
    "Grid.cells": {"indices"},
    # The peers' own positional signatures (py360convert.e2p, pytorch360convert.e2p), angles and sizes.
    "Camera.from_py360convert": {"in_rot_deg"},
    "Camera.from_pytorch360convert": {"h_deg", "v_deg", "out_hw", "in_rot_deg"},
}


def _public_callables():
    out = []
    for name in pg.__all__:
        obj = getattr(pg, name)
        if inspect.isfunction(obj):
            out.append((name, obj))
    for cls in (pg.Camera, pg.ErpWindow, pg.WindowedValues, pg.SphericalRegion, pg.Grid):
        for name, member in vars(cls).items():
            if name.startswith("_"):
                continue
            fn = member.__func__ if isinstance(member, (classmethod, staticmethod)) else member
            if inspect.isfunction(fn):
                out.append((f"{cls.__name__}.{name}", fn))
    return out


PUBLIC = _public_callables()


def test_public_api_is_found():
    names = {n for n, _ in PUBLIC}
    assert {"gaze", "backproject", "backproject_window", "region_cameras", "Camera.from_degrees", "ErpWindow.paste"} <= names


@pytest.mark.parametrize("name, fn", PUBLIC, ids=[n for n, _ in PUBLIC])
def test_options_are_keyword_only(name, fn):
    positional_defaults = {
        p.name
        for p in inspect.signature(fn).parameters.values()
        if p.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD and p.default is not inspect.Parameter.empty
    }
    assert positional_defaults == POSITIONAL_DATA.get(name, set()), f"{name}: make {positional_defaults} keyword-only"


def test_keyword_only_options_reject_positional_use():
    erp = np.zeros((8, 16), np.float32)
    cam = pg.Camera.from_degrees(0.0, 0.0, width=4)
    with pytest.raises(TypeError):
        pg.gaze(erp, cam, "nearest")
    with pytest.raises(TypeError):
        pg.backproject(np.zeros((4, 4), bool), cam, (8, 16), "nearest")


def _render_mean(cam):
    lon, lat = pg.erp_grid_lonlat((32, 64))
    return pg.gaze(jnp.sin(lon) * jnp.cos(lat), cam).mean()


@pytest.mark.parametrize("build", [pg.Camera.from_degrees, pg.Camera.from_radians])
def test_camera_constructors_trace_under_jit(build):
    f = jax.jit(lambda y, fov: build(y, 0.2, 0.1, fov, width=16, height=8).fx)
    eager = build(0.3, 0.2, 0.1, 1.1, width=16, height=8)
    assert float(f(0.3, 1.1)) == pytest.approx(float(eager.fx), rel=1e-6)
    # Validation only runs on concrete values: a traced FoV of any value passes, a concrete bad one raises.
    with pytest.raises(ValueError, match="fov_x"):
        build(0.0, 0.0, 0.0, 500.0, width=16)


@pytest.mark.parametrize("build", [pg.Camera.from_degrees, pg.Camera.from_radians])
def test_camera_constructors_trace_under_vmap(build):
    yaws = np.array([-1.0, 0.5, 2.0])
    mapped = jax.vmap(lambda y: build(y, 0.3, 0.0, 1.0, width=8).rotation())(jnp.asarray(yaws))
    batched = build(yaws, 0.3, 0.0, 1.0, width=8).rotation()
    np.testing.assert_allclose(mapped, batched, atol=1e-6)


def test_camera_constructor_traces_under_grad():
    # d/dyaw of a view's mean through from_degrees equals the radian path, scaled by pi/180.
    g_deg = jax.grad(lambda y: _render_mean(pg.Camera.from_degrees(y, 10.0, 0.0, 60.0, width=8)))(30.0)
    g_rad = jax.grad(lambda y: _render_mean(pg.Camera.from_radians(y, math.radians(10), 0.0, math.radians(60), width=8)))(math.radians(30))
    assert np.isfinite(float(g_deg)) and abs(float(g_rad)) > 1e-4
    assert float(g_deg) == pytest.approx(float(g_rad) * math.pi / 180, rel=1e-3)


def test_constructed_cameras_vmap_over_every_field():
    # Scalar arguments (roll, pitch) are broadcast to the batch: vmap maps every field.
    cams = pg.Camera.from_degrees([0.0, 90.0, 180.0], 10.0, width=8)
    assert all(np.shape(a) == (3,) for a in jax.tree.leaves(cams))
    out = jax.vmap(lambda c: c.rotation()[:, 2])(cams)
    np.testing.assert_allclose(out, np.asarray(cams.rotation())[:, :, 2], atol=1e-6)
    faces = pg.face_cameras(4)
    assert all(np.shape(a) == (6,) for a in jax.tree.leaves(faces))


def test_host_cameras_stay_on_the_host():
    # Host inputs give numpy float64 fields: planners never dispatch to a device.
    cam = pg.Camera.from_degrees(10.0, 20.0, 0.0, 90.0, width=32)
    assert all(isinstance(a, np.ndarray) and a.dtype == np.float64 for a in jax.tree.leaves(cam))
    assert isinstance(cam.rotation(), np.ndarray) and not isinstance(cam.fx, jax.Array)
    traced = pg.Camera.from_degrees(jnp.float32(10.0), 20.0, width=32)
    assert all(isinstance(a, jax.Array) for a in jax.tree.leaves(traced))
