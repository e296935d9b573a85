"""panogeo: differentiable, batched JAX geometry for equirectangular (ERP) panoramas.

The public API is flat and re-exported here; every convention (angle signs,
pixel centres, FoV definition) is stated once in :mod:`panogeo.conventions`.
"""

from . import io
from .backprojection import WindowedValues, backproject, backproject_window, footprint_window
from .camera import Camera
from .conventions import DEFAULT_FOV_CONVENTION, FovConvention, focal_from_fov, fov_from_focal
from .cubemap import c2e, e2c, face_cameras, faces_from_format, faces_to_format
from .erp_rotation import rotate_erp
from .framing import region_cameras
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
from .rotation import rotation_from_ypr, rotation_look_at, ypr_from_direction, ypr_from_rotation
from .sampling import remap, sample_erp
from .spherical import (
    angular_distance,
    erp_grid_lonlat,
    erp_row_solid_angles,
    lonlat_to_pixel,
    lonlat_to_vec,
    pixel_to_lonlat,
    pixel_to_vec,
    vec_to_lonlat,
    vec_to_pixel,
    wrap_lon,
)
from .views import gaze, gaze_coordinates
from .windows import ErpWindow, region_window

__version__ = "0.1.0"

__all__ = [
    "io", "Camera", "DEFAULT_FOV_CONVENTION", "ErpWindow", "FovConvention", "Grid", "HardCriteria", "SphericalRegion",
    "WindowedValues", "angular_distance", "backproject", "backproject_window", "binarize", "c2e", "crop_region",
    "e2c", "erp_grid_lonlat", "erp_row_solid_angles", "face_cameras", "faces_from_format", "faces_to_format",
    "focal_from_fov", "footprint_window", "fov_from_focal", "gaze", "gaze_coordinates", "hard_criteria",
    "lonlat_to_pixel", "lonlat_to_vec", "mask_region", "pixel_fraction", "pixel_to_lonlat", "pixel_to_vec",
    "region_cameras", "region_window", "remap", "rotate_erp", "rotation_from_ypr", "rotation_look_at", "sample_erp", "solid_angle_fraction",
    "touches_both_borders", "union_regions", "vec_to_lonlat", "vec_to_pixel", "wrap_lon", "ypr_from_direction",
    "ypr_from_rotation",
]
