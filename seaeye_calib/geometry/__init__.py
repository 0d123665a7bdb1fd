"""Geometry core: lens models, mount rotations, the sea with refraction, pixel ↔ range/bearing.

Pure JAX, no I/O; every function broadcasts and is differentiable. Conventions: docs/conventions.md.
"""

from seaeye_calib.geometry.camera import (
    Camera as Camera,
    R_level_cam as R_level_cam,
    dip_rad as dip_rad,
    horizon_curve as horizon_curve,
    horizon_distance_m as horizon_distance_m,
    horizon_elevation_residual_rad as horizon_elevation_residual_rad,
    horizon_v_at_u as horizon_v_at_u,
    in_image as in_image,
    pixel_to_azimuth_depression as pixel_to_azimuth_depression,
    pixel_to_range_bearing as pixel_to_range_bearing,
    pixel_to_v_level as pixel_to_v_level,
    range_bearing_to_pixel as range_bearing_to_pixel,
)
from seaeye_calib.geometry.flat import ThesisFlat as ThesisFlat
from seaeye_calib.geometry.lens import (
    LENSMODEL_NPARAMS as LENSMODEL_NPARAMS,
    lensmodel_nparams as lensmodel_nparams,
    project as project,
    unproject as unproject,
)
