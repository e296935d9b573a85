"""panogeo.torch: tensors in and out, autograd through JAX's VJP, DLPack, devices, and torch staying optional."""

import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

torch = pytest.importorskip("torch")

import panogeo as pg  # noqa: E402
import panogeo.torch as pt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ERP_HW = (8, 16)


def _erp(dtype=torch.float64, seed=0, channels=2):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(*ERP_HW, channels, generator=g, dtype=dtype)


def _angles(dtype=torch.float64):
    # yaw, pitch, roll, fov_x: away from pixel-exact positions so the bilinear map is smooth there.
    return [torch.tensor(v, dtype=dtype, requires_grad=True) for v in (0.37, 0.21, -0.13, 1.31)]


def test_gaze_gradients_equal_finite_differences():
    with jax.enable_x64(True):
        def f(erp, yaw, pitch, roll, fov_x):
            cam = pt.camera_from_radians(yaw, pitch, roll, fov_x, width=5, height=4)
            return pt.gaze(erp, cam)

        erp = _erp(channels=1)[:6, :12].contiguous().requires_grad_(True)  # a small panorama: one FD column per pixel
        assert torch.autograd.gradcheck(f, (erp, *_angles()), eps=1e-6, atol=1e-6, rtol=1e-4)


def test_gaze_gradients_equal_jax_gradients():
    erp_np = _erp(torch.float32).numpy()
    w = np.random.default_rng(1).normal(size=(4, 6, 2)).astype(np.float32)  # a loss that weighs every pixel differently

    def loss_jax(erp, yaw, pitch, roll, fov_x):
        return (pg.gaze(erp, pg.Camera.from_radians(yaw, pitch, roll, fov_x, width=6, height=4)) * w).sum()

    angles = [0.37, 0.21, -0.13, 1.31]
    ref = jax.grad(loss_jax, argnums=(0, 1, 2, 3, 4))(jnp.asarray(erp_np), *(jnp.float32(a) for a in angles))
    erp = torch.from_numpy(erp_np.copy()).requires_grad_(True)
    yaw, pitch, roll, fov_x = _angles(torch.float32)
    loss = (pt.gaze(erp, pt.camera_from_radians(yaw, pitch, roll, fov_x, width=6, height=4)) * torch.from_numpy(w)).sum()
    loss.backward()
    got = [erp.grad, yaw.grad, pitch.grad, roll.grad, fov_x.grad]
    for g, r in zip(got, ref):
        assert g.dtype == torch.float32
        np.testing.assert_allclose(g.numpy(), np.asarray(r), rtol=1e-4, atol=1e-5)
    assert all(float(g.abs().sum()) > 0 for g in got)


def test_values_equal_panogeo_and_kernels_differentiate():
    erp = _erp(torch.float32, channels=3)
    cam = pg.Camera.from_degrees([10.0, 170.0], [5.0, -60.0], 0.0, 70.0, width=6, height=5)
    np.testing.assert_array_equal(pt.gaze(erp, cam).numpy(), pg.gaze(erp.numpy(), cam))
    views = pt.gaze(erp, cam)
    vals, valid = pt.backproject(views, cam, ERP_HW, merge="max")
    ref_vals, ref_valid = pg.backproject(views.numpy(), cam, ERP_HW, merge="max")
    np.testing.assert_array_equal(vals.numpy(), ref_vals)
    assert valid.dtype == torch.bool and np.array_equal(valid.numpy(), ref_valid)
    dice = pt.e2c(erp, 4)
    np.testing.assert_array_equal(dice.numpy(), pg.e2c(erp.numpy(), 4))
    faces = pt.e2c(erp, 4, cube_format="dict")
    assert set(faces) == set("FRBLUD") and all(isinstance(t, torch.Tensor) for t in faces.values())
    np.testing.assert_allclose(pt.c2e(faces, ERP_HW, cube_format="dict").numpy(), pg.c2e(dice.numpy(), ERP_HW), atol=1e-6)
    # Gradients of the other kernels are JAX's.
    with jax.enable_x64(True):
        e = _erp(channels=1)[:4, :8].contiguous().requires_grad_(True)
        assert torch.autograd.gradcheck(lambda x: pt.c2e(pt.e2c(x, 2, cube_format="horizon"), (4, 8), cube_format="horizon"), (e,), atol=1e-6, fast_mode=True)
        v = torch.rand(3, 4, dtype=torch.float64, requires_grad=True)
        yaw = torch.tensor(0.4, dtype=torch.float64, requires_grad=True)
        bp = lambda v, yaw: pt.backproject(v, pt.camera_from_radians(yaw, 0.2, 0.0, 1.2, width=4, height=3), ERP_HW, mode="bilinear")[0]  # noqa: E731
        assert torch.autograd.gradcheck(bp, (v, yaw), atol=1e-6, fast_mode=True)


def test_dlpack_is_zero_copy_on_cpu_and_dtypes_round_trip():
    t = torch.arange(24, dtype=torch.float32).reshape(2, 3, 4)
    a = pt.to_jax(t)
    assert a.unsafe_buffer_pointer() == t.data_ptr()
    b = jnp.sin(a)
    assert pt.to_torch(b).data_ptr() == b.unsafe_buffer_pointer()
    m = pt.to_torch(jnp.asarray([True, False]))
    assert m.dtype == torch.bool and m.tolist() == [True, False]
    assert pt.to_jax(torch.tensor([True, False])).dtype == jnp.bool_
    u8 = torch.randint(0, 255, (*ERP_HW, 3), dtype=torch.uint8)
    view = pt.gaze(u8, pg.Camera.from_degrees(0.0, 0.0, 0.0, 90.0, width=4))
    assert view.dtype == torch.uint8 and view.shape == (4, 4, 3)


def test_no_grad_and_non_float_inputs_stay_out_of_autograd():
    erp = _erp(torch.float32).requires_grad_(True)
    cam = pg.Camera.from_degrees(0.0, 0.0, 0.0, 90.0, width=4)
    with torch.no_grad():
        assert pt.gaze(erp, cam).grad_fn is None
    assert pt.gaze(erp, cam).grad_fn is not None
    assert pt.gaze(erp.detach(), cam).grad_fn is None


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_tensor_stays_on_cuda():
    erp = _erp(torch.float32).cuda().requires_grad_(True)
    yaw = torch.tensor(0.3, device="cuda", requires_grad=True)
    cam = pt.camera_from_radians(yaw, 0.1, 0.0, 1.2, width=6, height=4)
    view = pt.gaze(erp, cam)
    assert view.device.type == "cuda"
    view.sum().backward()
    assert erp.grad.device.type == "cuda" and yaw.grad.device.type == "cuda"
    with torch.no_grad():
        assert pt.gaze(erp, cam).device.type == "cuda"


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, cwd=ROOT, timeout=300)


def test_import_panogeo_never_imports_torch():
    r = _run("""
        import sys
        import panogeo as pg
        import panogeo.peers, panogeo.frames
        assert "torch" not in sys.modules, "import panogeo imported torch"
        print("ok")
        """)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr


def test_panogeo_works_with_torch_blocked_and_panogeo_torch_names_the_extra():
    r = _run("""
        import sys
        sys.modules["torch"] = None  # as if torch were not installed
        import numpy as np, panogeo as pg
        print(pg.gaze(np.zeros((8, 16), np.float32), pg.Camera.from_py360convert(90, 0, 0, (4, 4))).shape)
        try:
            import panogeo.torch
        except ImportError as e:
            print("ImportError:", e)
        """)
    assert r.returncode == 0, r.stderr
    assert "(4, 4)" in r.stdout and "ImportError: panogeo.torch needs PyTorch: pip install 'panogeo[torch]'" in r.stdout
