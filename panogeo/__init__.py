"""panogeo: differentiable, batched JAX geometry for equirectangular (ERP) panoramas.

Three layers, as kornia composes its geometry:

- **primitives** (`panogeo.conventions`, re-exported by
  `panogeo.spherical` and `panogeo.rotation`): every convention
  written once as a formula that computes in numpy (float64, host) or in
  ``jax.numpy`` (jit/vmap/grad) depending on its inputs;
- **planners** (host code on the primitives): `region_cameras`,
  `view_shape`, `footprint_window`, `region_window`,
  `region_erp_width`, `view_erp_width` and the tile plans of
  `panogeo.tiles`;
- **kernels** (jitted, on the same primitives): `gaze`,
  `gaze_coordinates`, `backproject`, `backproject_window`,
  `c2e`, `e2c`, `rotate_erp`, `remap`,
  `sample_erp`, `crop_region`.

Host planners on view masks: `view_mask_region` (the spherical region
a view mask covers) and `view_border_contact` (where the view's
border cuts it).

The public API is flat and re-exported here; options of public functions are
keyword-only. `panogeo.peers` turns py360convert's, pytorch360convert's
and equilib's arguments into cameras (``Camera.from_py360convert`` ...),
`panogeo.frames` converts to OpenCV's and OpenGL's frames, and
`panogeo.torch` (imported only on request) runs the kernels on torch
tensors with autograd.
"""

from . import compile_cache, conventions, frames, io, peers, tiles
from .backprojection import WindowedValues, backproject, backproject_window
from .bfov import bfov_camera, bfov_from_camera, bfov_from_mask, bfov_intersection, bfov_iou, bfov_mask, bfov_nms, bfov_solid_angle, from_sph2pob, to_sph2pob
from .camera import Camera
from .compile_cache import disable_compilation_cache, enable_compilation_cache
from .conventions import (
    DEFAULT_FOV_CONVENTION,
    FovConvention,
    erp_pixels_per_radian,
    focal_from_fov,
    fov_from_focal,
    image_center,
    matching_fov,
)
from .cubemap import CubemapSampler, c2e, e2c, face_cameras, faces_from_format, faces_to_format
from .erp_rotation import rotate_erp
from .fitting import CameraFit, fit_camera, photo_loss
from .framing import region_cameras, view_shape
from .masks import (
    HardCriteria,
    binarize,
    hard_criteria,
    mask_region,
    pixel_fraction,
    solid_angle_fraction,
    touches_both_borders,
)
from .regions import Grid, SphericalRegion, crop_region, union_regions
from .resolution import region_erp_width, view_erp_width
from .rotation import rotation_from_ypr, rotation_look_at, ypr_from_direction, ypr_from_rotation
from .sampling import remap, sample_erp
from .spherical import (
    angular_distance,
    erp_grid_lonlat,
    fibonacci_directions,
    erp_row_solid_angles,
    lonlat_to_pixel,
    lonlat_to_vec,
    pixel_to_lonlat,
    pixel_to_vec,
    vec_to_lonlat,
    vec_to_pixel,
    wrap_lon,
)
from .upright import UprightFit, upright, upright_rotation
from .view_masks import view_border_contact, view_mask_region
from .views import ViewSampler, gaze, gaze_coordinates
from .windows import ErpWindow, footprint_window, region_window

__version__ = "0.1.0"

__all__ = [
    "compile_cache", "conventions", "frames", "io", "peers", "tiles", "Camera", "CubemapSampler", "DEFAULT_FOV_CONVENTION", "ErpWindow", "FovConvention", "Grid",
    "HardCriteria",
    "SphericalRegion", "ViewSampler", "WindowedValues", "angular_distance", "backproject", "backproject_window", "binarize", "c2e",
    "crop_region", "disable_compilation_cache", "e2c", "enable_compilation_cache", "erp_grid_lonlat", "erp_pixels_per_radian", "fibonacci_directions", "erp_row_solid_angles", "face_cameras",
    "faces_from_format", "faces_to_format", "focal_from_fov", "footprint_window", "fov_from_focal", "gaze",
    "gaze_coordinates", "hard_criteria", "image_center", "lonlat_to_pixel", "lonlat_to_vec", "mask_region",
    "matching_fov", "pixel_fraction", "pixel_to_lonlat", "pixel_to_vec", "region_cameras", "region_erp_width",
    "region_window", "remap", "rotate_erp", "rotation_from_ypr", "rotation_look_at", "sample_erp",
    "solid_angle_fraction", "touches_both_borders", "union_regions", "vec_to_lonlat", "vec_to_pixel", "view_border_contact", "view_erp_width", "view_mask_region",
    "view_shape", "wrap_lon", "ypr_from_direction", "ypr_from_rotation",
    "CameraFit", "fit_camera", "photo_loss", "UprightFit", "upright", "upright_rotation",
    "bfov_camera", "bfov_from_camera", "bfov_from_mask", "bfov_intersection", "bfov_iou", "bfov_mask", "bfov_nms", "bfov_solid_angle",
    "from_sph2pob", "to_sph2pob",
]
