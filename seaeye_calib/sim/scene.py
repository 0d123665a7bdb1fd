"""What the camera sees of each vessel in one frame: truth geometry and projected faces.

Geometry (DESIGN §4, §6). Positions live on the WGS84 ellipsoid (tracks, GeographicLib); the camera
model lives on a sphere of effective radius R_eff = R / (1 − k). The two meet through range and
bearing only: a vessel whose hull centre is at geodesic distance s and geodesic azimuth α from the
camera (WGS84 ``Inverse``) is drawn at surface distance s and relative bearing α − heading on the
camera's sphere, turned by its aspect γ = heading_vessel − α₂ (α₂: azimuth of the geodesic at the
vessel) relative to the line of sight. So the camera geometry is fed exactly the geodesic distance,
which is what AIS-based ranges measure; the ellipsoid's different curvature (a few tenths of a per
cent of the s/2R term of the depression) is below 0.01 px everywhere and is not modelled.

Truth waterline point W. The image's bottom edge of a hull at its middle is the near-side
waterline, not the hull centre: W is where the line of sight through the hull centre enters the
waterline contour, at distance d_near in front of the centre. Its range (truth ``range_m``) is
s_centre − d_near along the same geodesic, so its bearing is the centre's bearing; its latitude and
longitude are given too. The hull centre's own range and bearing are kept as ``centre_range_m``.

Hull-down. A sea point or hull point nearer than the horizon distance s_h is never hidden by the
Earth; one beyond is visible only above the horizon (its ray must pass above the tangent to the
sea). A vessel whose waterline reaches beyond s_h is therefore clipped by the horizon curve (for
its parts nearer than s_h the clip is below 0.001 px from exact, since there the waterline lies
within 1e-6 rad of the dip).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from geographiclib.geodesic import Geodesic

from seaeye_calib.nav.geodesy import wrap180
from seaeye_calib.sim import npgeom
from seaeye_calib.sim.fleet import Placed
from seaeye_calib.sim.options import transmittance
from seaeye_calib.sim.raster import clip_polygon_rect, densify
from seaeye_calib.sim.vessels import waterline_distance_m

_GEOD = Geodesic.WGS84
_INV = Geodesic.DISTANCE | Geodesic.AZIMUTH


@dataclass
class Face:
    """A visible planar face of a vessel part, projected to the image."""

    poly_px: np.ndarray  # (n, 2) pixels, closed, densified (≤ 3 px per edge piece)
    normal_level: np.ndarray  # (3,) outward unit normal in the level frame
    albedo: tuple[float, float, float]
    depth_m: float  # distance of the face centroid from the camera


@dataclass
class VesselView:
    """One vessel in one frame."""

    placed: Placed | None  # None in the slim copies sent between processes
    vessel_id: int
    centre_lat: float
    centre_lon: float
    heading_deg: float
    cog_deg: float
    sog_mps: float
    centre_range_m: float
    azimuth_deg: float  # true azimuth from the camera (geodesic, at the camera)
    rel_bearing_deg: float  # in (−180, 180]
    aspect_deg: float  # vessel heading − azimuth of the line of sight at the vessel
    d_near_m: float
    range_m: float  # waterline point W
    wl_lat: float
    wl_lon: float
    s_min_m: float  # nearest / farthest waterline contour range
    s_max_m: float
    hull_down: bool
    transmittance: float
    faces: list[Face] = field(default_factory=list)
    w_px: np.ndarray | None = None  # numpy projection of W (the truth pixel comes from the core)
    wl_slope: float | None = None  # dv/du of the image of the waterline contour at W


def vessel_view(p: Placed, t: float, cam_lat: float, cam_lon: float, own_heading_deg: float,
                horizon_m: float, visibility_m: float) -> VesselView:
    """Truth geometry of vessel ``p`` at time ``t`` seen from the camera at (cam_lat, cam_lon)."""
    lat, lon, hdg, cog, sog = (float(x) for x in p.track.at(t))
    g = _GEOD.Inverse(cam_lat, cam_lon, lat, lon, _INV)
    s_c, azi1, azi2 = g["s12"], g["azi1"], g["azi2"]
    aspect = float(wrap180(hdg - azi2))
    ga = np.radians(aspect)
    # line of sight towards the camera, in the vessel frame (x fwd, y stbd)
    to_cam = -np.array([np.cos(ga), -np.sin(ga)])
    d_near = waterline_distance_m(p.vessel.waterline, to_cam)
    s_w = s_c - d_near
    gw = _GEOD.Direct(cam_lat, cam_lon, azi1, s_w)
    wl = p.vessel.waterline
    along = wl[:, 0] * np.cos(ga) - wl[:, 1] * np.sin(ga)  # component along the line of sight
    s_min, s_max = s_c + float(along.min()), s_c + float(along.max())
    return VesselView(placed=p, vessel_id=p.vessel.vessel_id, centre_lat=lat, centre_lon=lon, heading_deg=hdg, cog_deg=cog, sog_mps=sog,
                      centre_range_m=s_c, azimuth_deg=azi1 % 360.0,
                      rel_bearing_deg=float(wrap180(azi1 - own_heading_deg)), aspect_deg=aspect,
                      d_near_m=d_near, range_m=s_w, wl_lat=gw["lat2"], wl_lon=gw["lon2"], s_min_m=s_min,
                      s_max_m=s_max, hull_down=bool(s_max >= horizon_m),
                      transmittance=float(transmittance(s_w, visibility_m)))


def vessel_frame_level(view: VesselView, height_m: float, r_eff_m: float):
    """(origin, bow, stbd, up) of the vessel frame in the camera's level frame (sphere of R_eff)."""
    b = np.radians(view.rel_bearing_deg)
    p0, up, e_r, e_t = npgeom.sea_point_level(view.centre_range_m, b, height_m, r_eff_m)
    ga = np.radians(view.aspect_deg)
    bow = np.cos(ga) * e_r + np.sin(ga) * e_t
    stbd = -np.sin(ga) * e_r + np.cos(ga) * e_t
    return p0, bow, stbd, up


def to_level(xyz: np.ndarray, frame) -> np.ndarray:
    p0, bow, stbd, up = frame
    return p0 + xyz[..., 0:1] * bow + xyz[..., 1:2] * stbd + xyz[..., 2:3] * up


def _waterline_slope(view: VesselView, frame, R_level_cam, intrinsics) -> float | None:
    """Slope dv/du of the projected waterline contour at W (from points 0.5 m either side of W)."""
    plan = view.placed.vessel.waterline
    ga = np.radians(view.aspect_deg)
    d = -np.array([np.cos(ga), -np.sin(ga)])
    w = view.d_near_m * d
    n = len(plan)
    for i in range(n):  # the contour edge through W
        a, b = plan[i], plan[(i + 1) % n]
        e = b - a
        cross = (w - a)[0] * e[1] - (w - a)[1] * e[0]
        t = np.dot(w - a, e) / np.dot(e, e)
        if abs(cross) < 1e-6 * np.dot(e, e) ** 0.5 + 1e-9 and -1e-9 <= t <= 1 + 1e-9:
            tang = e / np.hypot(*e)
            pts = np.array([[*(w - 0.5 * tang), 0.0], [*(w + 0.5 * tang), 0.0]])
            q = npgeom.project_level(R_level_cam, to_level(pts, frame), intrinsics)
            du, dv = q[1] - q[0]
            return float(dv / du) if abs(du) > 1e-12 else None
    return None


def _area_px(q: np.ndarray) -> float:
    x, y = q[:, 0], q[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def project_faces(view: VesselView, R_level_cam: np.ndarray, intrinsics: np.ndarray, height_m: float,
                  r_eff_m: float, clip_r: float, max_step_px: float = 3.0) -> None:
    """Fill ``view.faces`` with the camera-facing faces of every part, projected (NumPy lens).

    Nothing is drawn for a vessel with any vertex less than 1 m in front of the camera plane, or lying
    wholly outside the lens's clip square. Polygons are clipped in normalised pinhole coordinates to
    |x|, |y| ≤ ``clip_r`` (beyond the image corners, inside the lens's fold) before distortion, and
    densified so that straight 3-D edges bend with the lens (pieces ≤ ``max_step_px``; the chord
    error of a 3 px piece is < 0.01 px).
    """
    # W on the sea sphere (the truth point); the rigid hull's waterline plane is tangent at the hull
    # centre, d²/2R above the sphere at W: ≤ 1.5 mm for a 300 m ship, ≤ 2e-4 px in the image
    w3 = npgeom.sea_point_level(view.range_m, np.radians(view.rel_bearing_deg), height_m, r_eff_m)[0]
    view.w_px = npgeom.project_level(R_level_cam, w3, intrinsics)
    view.faces = []
    # far outside the field of view: nothing to draw
    axis_az = np.degrees(np.arctan2(R_level_cam[1, 2], R_level_cam[0, 2]))
    off = abs(float(wrap180(view.rel_bearing_deg - axis_az)))
    half_size = np.degrees(np.arctan2(0.5 * view.placed.vessel.length_m, max(view.centre_range_m, 1.0)))
    if off - half_size > np.degrees(np.arctan(clip_r * np.sqrt(2.0))) + 10.0:
        return
    frame = vessel_frame_level(view, height_m, r_eff_m)
    view.wl_slope = _waterline_slope(view, frame, R_level_cam, intrinsics)
    f_max = float(max(intrinsics[0], intrinsics[1]))
    polys, normals, albedos = [], [], []
    for part in view.placed.vessel.parts:
        plan = part.plan
        n = len(plan)
        a, b = plan, np.roll(plan, -1, axis=0)
        e = b - a
        nrm = np.stack([e[:, 1], -e[:, 0]], axis=-1)
        flip = np.sum(nrm * (a - plan.mean(axis=0)), axis=-1) < 0
        nrm[flip] = -nrm[flip]
        nrm /= np.hypot(nrm[:, 0], nrm[:, 1])[:, None]
        z0, z1 = np.full(n, part.z0), np.full(n, part.z1)
        quads = np.stack([np.column_stack([a, z0]), np.column_stack([b, z0]), np.column_stack([b, z1]),
                          np.column_stack([a, z1])], axis=1)  # (n, 4, 3)
        polys += list(quads)
        normals += list(np.column_stack([nrm, np.zeros(n)]))
        polys.append(np.column_stack([plan, z1]))
        normals.append(np.array([0.0, 0.0, 1.0]))
        albedos += [part.albedo] * (n + 1)
    verts = np.concatenate(polys)
    P_all = to_level(verts, frame)
    pc_all = npgeom.cam_from_level(R_level_cam, P_all)
    if np.any(pc_all[:, 2] < 1.0):
        return
    xy_all = pc_all[:, :2] / pc_all[:, 2:3]
    if np.all(xy_all[:, 0] > clip_r) or np.all(xy_all[:, 0] < -clip_r) or np.all(xy_all[:, 1] > clip_r) \
            or np.all(xy_all[:, 1] < -clip_r):
        return
    nrm_all = np.asarray(normals)
    nl_all = nrm_all[:, 0:1] * frame[1] + nrm_all[:, 1:2] * frame[2] + nrm_all[:, 2:3] * frame[3]
    sizes = np.array([len(p) for p in polys])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    cen = np.add.reduceat(P_all, starts, axis=0) / sizes[:, None]
    facing = np.sum(nl_all * cen, axis=1) < 0.0  # camera at the origin
    # the next vertex of every vertex within its own polygon
    nxt = np.arange(len(P_all)) + 1
    nxt[starts + sizes - 1] = starts
    seg_px = np.hypot(*(xy_all[nxt] - xy_all).T) * f_max
    needs_clip = np.maximum.reduceat(np.max(np.abs(xy_all), axis=1), starts) > clip_r
    needs_dense = np.maximum.reduceat(seg_px, starts) > max_step_px
    faces: list[Face] = []
    plain = []  # faces that go straight through the lens: one batched call
    for j in np.flatnonzero(facing):
        xy = xy_all[starts[j]:starts[j] + sizes[j]]
        if needs_clip[j]:
            xy = clip_polygon_rect(xy, -clip_r, clip_r, -clip_r, clip_r)
            if len(xy) < 3:
                continue
            xy = densify(xy, max_step_px / f_max)
        elif needs_dense[j]:
            xy = densify(xy, max_step_px / f_max)
        else:
            plain.append(j)
            continue
        faces.append(Face(npgeom.distort(xy, intrinsics), nl_all[j], albedos[j], float(np.sqrt(cen[j] @ cen[j]))))
    if plain:
        idx = np.concatenate([np.arange(starts[j], starts[j] + sizes[j]) for j in plain])
        q_all = npgeom.distort(xy_all[idx], intrinsics)
        k = 0
        for j in plain:
            faces.append(Face(q_all[k:k + sizes[j]], nl_all[j], albedos[j], float(np.sqrt(cen[j] @ cen[j]))))
            k += sizes[j]
    # faces seen edge-on cover nothing: drop those under 0.02 px² (shoelace area)
    faces = [f for f in faces if _area_px(f.poly_px) >= 0.02]
    faces.sort(key=lambda f: -f.depth_m)  # far faces first (painter's order within the vessel)
    view.faces = faces
