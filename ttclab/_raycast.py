"""Analytic ray casting of the synthetic world (private helper of :mod:`ttclab.synthetic`).

The world (frame W) is z-up with the ground plane z = 0. It holds vertical cylinders (trees, pedestrians)
and yaw-rotated boxes (walls), all standing on the ground and taller than the camera (so their tops are
never seen from below and need no caps). Every camera pixel is a ray ``o + t·d`` with ``d`` the
undistorted normalised ray of that (distorted) pixel rotated into W and scaled so that its camera-frame
z is 1: the ray parameter ``t`` of a hit is therefore directly the z-depth in that camera.

Textures are deterministic functions of *surface* coordinates (world-fixed for static objects,
body-fixed for moving ones), so a surface point keeps its appearance from frame to frame and keypoints
can be tracked. They are multi-octave value noise (Perlin, "An image synthesizer", SIGGRAPH 1985;
here the lattice-value variant) low-pass filtered by the pixel footprint (octaves above the pixel
Nyquist rate fade to their mean, a cheap form of mip-mapping that prevents aliasing shimmer), plus
thresholded spots, bark cracks and bricks that give sharp corners for ORB/SIFT/XFeat. Shading is
Lambertian with one sun direction and an ambient term.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

SKY = -1
GROUND = 0
_NEAR_M = 1e-3

# Sky colours (linear RGB in [0, 1]): horizon and zenith of the gradient.
SKY_HORIZON_RGB = np.array([0.80, 0.85, 0.92])
SKY_ZENITH_RGB = np.array([0.30, 0.50, 0.85])


@dataclass
class CameraModel:
    """A pinhole + radtan camera with its precomputed per-pixel rays.

    Attributes:
        K: (3, 3) intrinsics.
        dist: (4,) radtan coefficients k1, k2, p1, p2.
        width, height: image size in pixels.
        rays: (H, W, 3) undistorted normalised rays (x, y, 1) of the pixel centres, camera frame.
        col_x: (W, 2) min/max of the ray x over each pixel column (for screen-space culling).
        row_y: (H, 2) min/max of the ray y over each pixel row.
    """

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int
    rays: np.ndarray = field(repr=False)
    col_x: np.ndarray = field(repr=False)
    row_y: np.ndarray = field(repr=False)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])


def undistort_exact(uv: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Undistorted normalised coordinates (x, y) of distorted pixels, iterated to convergence.

    ``cv2.undistortPoints`` stops after 5 fixed-point iterations by default; a tight termination
    criterion makes the rendered rays consistent with the written calibration to ~1e-9.

    Args:
        uv: (N, 2) distorted pixel coordinates.
        K: (3, 3) intrinsics.
        dist: (4,) radtan coefficients.

    Returns:
        (N, 2) normalised undistorted coordinates.
    """
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    out = cv2.undistortPoints(
        np.asarray(uv, np.float64).reshape(-1, 1, 2), K, np.asarray(dist, np.float64), criteria=crit
    )
    return out.reshape(-1, 2)


def make_camera(K: np.ndarray, dist: np.ndarray, width: int, height: int) -> CameraModel:
    """Build a :class:`CameraModel`: one ray per distorted pixel centre (undistorted with ``dist``)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    xy = undistort_exact(np.stack([u.ravel(), v.ravel()], axis=1), K, dist).reshape(height, width, 2)
    rays = np.concatenate([xy, np.ones((height, width, 1))], axis=2)
    col_x = np.stack([xy[..., 0].min(axis=0), xy[..., 0].max(axis=0)], axis=1)
    row_y = np.stack([xy[..., 1].min(axis=1), xy[..., 1].max(axis=1)], axis=1)
    K, dist = np.asarray(K, np.float64), np.asarray(dist, np.float64)
    return CameraModel(K, dist, width, height, rays, col_x, row_y)


@dataclass
class Primitive:
    """One object of the world.

    Attributes:
        kind: "cylinder" (trees, pedestrians) or "box" (walls).
        material: texture family: "bark", "bark_dark", "wall", "pedestrian".
        radius_m: cylinder radius (boxes: half thickness, i.e. half extent along the box's local x).
        height_m: height above the ground (objects stand on z = 0).
        half_width_m: boxes only: half extent along the box's local y.
        yaw_rad: boxes only: rotation of the local x axis about W's z axis.
        tex_seed: texture seed (independent of the object's index in the scene).
        key_t_s: (M,) times of the motion waypoints (M = 1: static).
        key_xy: (M, 2) reference point (cylinder axis / box centre) in W at those times; linear in between,
            held constant outside.
        colour: (3,) main RGB albedo of the material (shirt colour of a pedestrian, tint of a tree).
    """

    kind: str
    material: str
    radius_m: float
    height_m: float
    key_t_s: np.ndarray
    key_xy: np.ndarray
    tex_seed: int
    half_width_m: float = 0.0
    yaw_rad: float = 0.0
    colour: tuple[float, float, float] = (0.5, 0.5, 0.5)

    @property
    def moving(self) -> bool:
        return len(self.key_t_s) > 1 and bool(np.any(np.ptp(self.key_xy, axis=0) > 0))

    def center_at(self, t_s: float) -> np.ndarray:
        """(2,) reference point in W at time ``t_s``."""
        if len(self.key_t_s) == 1:
            return self.key_xy[0].astype(np.float64)
        return np.array([np.interp(t_s, self.key_t_s, self.key_xy[:, i]) for i in range(2)])

    def velocity_at(self, t_s: float) -> np.ndarray:
        """(2,) velocity in W (m/s): slope of the waypoint segment containing ``t_s`` (the later one at a
        waypoint), zero outside the waypoint span."""
        kt = self.key_t_s
        if len(kt) == 1 or t_s < kt[0] or t_s >= kt[-1]:
            return np.zeros(2)
        i = int(np.searchsorted(kt, t_s, side="right")) - 1
        return (self.key_xy[i + 1] - self.key_xy[i]) / (kt[i + 1] - kt[i])

    def corners_w(self, t_s: float) -> np.ndarray:
        """(8, 3) corners of a W-aligned bounding box (for screen-space culling)."""
        c = self.center_at(t_s)
        if self.kind == "cylinder":
            ex = ey = self.radius_m
        else:
            ca, sa = abs(np.cos(self.yaw_rad)), abs(np.sin(self.yaw_rad))
            ex = ca * self.radius_m + sa * self.half_width_m
            ey = sa * self.radius_m + ca * self.half_width_m
        xs = (c[0] - ex, c[0] + ex)
        ys = (c[1] - ey, c[1] + ey)
        zs = (0.0, self.height_m)
        return np.array([[x, y, z] for x in xs for y in ys for z in zs])


@dataclass
class Lighting:
    """Sun direction (unit, W, pointing *towards* the sun), ambient fraction and sky colours."""

    sun_w: np.ndarray
    ambient: float = 0.35


@dataclass
class RenderResult:
    """Output of :func:`render`.

    Attributes:
        depth: (H, W) float64 z-depth in the camera (m), ``inf`` where the ray hits nothing (sky).
        obj: (H, W) int16 id: -1 sky, 0 ground, k >= 1 primitive k-1.
        image: (H, W, 3) float64 linear RGB in [0, 1], or None for a geometry-only render.
        points_w: (H, W, 3) hit points in W (NaN for sky); only when requested.
    """

    depth: np.ndarray
    obj: np.ndarray
    image: np.ndarray | None
    points_w: np.ndarray | None = None


def _screen_block(cam: CameraModel, R_wc: np.ndarray, c_w: np.ndarray, corners_w: np.ndarray):
    """Row/column slices of the pixels that can see a bounding box, or None when it is off-screen."""
    pc = (corners_w - c_w) @ R_wc  # = R_wcᵀ (p − c), camera frame
    z = pc[:, 2]
    if np.all(z <= _NEAR_M):
        return None
    if np.any(z <= _NEAR_M):  # straddles the image plane: test every pixel
        return slice(0, cam.height), slice(0, cam.width)
    x = pc[:, 0] / z
    y = pc[:, 1] / z
    cols = np.nonzero((cam.col_x[:, 1] >= x.min()) & (cam.col_x[:, 0] <= x.max()))[0]
    rows = np.nonzero((cam.row_y[:, 1] >= y.min()) & (cam.row_y[:, 0] <= y.max()))[0]
    if len(cols) == 0 or len(rows) == 0:
        return None
    return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)


def intersect(prim: Primitive, center_xy: np.ndarray, o_w: np.ndarray, d_w: np.ndarray) -> np.ndarray:
    """Ray parameter of the first hit of rays ``o + t d`` with a primitive (``inf`` = miss).

    Args:
        prim: the primitive.
        center_xy: (2,) its reference point at the render time.
        o_w: (3,) ray origin (camera centre) in W.
        d_w: (..., 3) ray directions in W.

    Returns:
        (...,) t of the nearest hit in front of the origin, ``inf`` where the ray misses.
    """
    ox, oy = o_w[0] - center_xy[0], o_w[1] - center_xy[1]
    dx, dy, dz = d_w[..., 0], d_w[..., 1], d_w[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        if prim.kind == "cylinder":
            a = dx * dx + dy * dy
            b = ox * dx + oy * dy
            c = ox * ox + oy * oy - prim.radius_m**2
            disc = b * b - a * c
            t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
            ok = (disc >= 0) & (a > 1e-12) & (t > _NEAR_M)
        elif prim.kind == "box":
            cy_, sy_ = np.cos(prim.yaw_rad), np.sin(prim.yaw_rad)
            olx, oly = cy_ * ox + sy_ * oy, -sy_ * ox + cy_ * oy
            dlx, dly = cy_ * dx + sy_ * dy, -sy_ * dx + cy_ * dy
            t1, t2 = (-prim.radius_m - olx) / dlx, (prim.radius_m - olx) / dlx
            t3, t4 = (-prim.half_width_m - oly) / dly, (prim.half_width_m - oly) / dly
            t = np.maximum(np.minimum(t1, t2), np.minimum(t3, t4))
            tfar = np.minimum(np.maximum(t1, t2), np.maximum(t3, t4))
            ok = (t <= tfar) & (t > _NEAR_M)
        else:
            raise ValueError(f"unknown primitive kind {prim.kind!r} (expected 'cylinder' or 'box')")
        z = o_w[2] + t * dz
        ok &= (z >= 0.0) & (z <= prim.height_m)
    return np.where(ok, t, np.inf)


# ----------------------------------------------------------------------------------------------- noise
_M1, _M2 = np.uint32(0x8DA6B343), np.uint32(0xD8163841)
_A1, _A2 = np.uint32(0x2C1B3C6D), np.uint32(0x297A2D39)


def _hash01(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Deterministic hash of integer lattice points to [0, 1) (integer avalanche mixing, uint32)."""
    hx = (ix & 0xFFFFFFFF).astype(np.uint32)
    hy = (iy & 0xFFFFFFFF).astype(np.uint32)
    h = (hx * _M1) ^ (hy * _M2) ^ np.uint32((seed * 0x9E3779B1) & 0xFFFFFFFF)
    h ^= h >> np.uint32(15)
    h *= _A1
    h ^= h >> np.uint32(12)
    h *= _A2
    h ^= h >> np.uint32(15)
    return h.astype(np.float64) * (1.0 / 4294967296.0)


def value_noise(u: np.ndarray, v: np.ndarray, seed: int, period_u: int | None = None) -> np.ndarray:
    """Smooth lattice value noise in [0, 1] at (u, v) lattice units; optionally periodic in u."""
    fu, fv = np.floor(u), np.floor(v)
    iu, iv = fu.astype(np.int64), fv.astype(np.int64)
    su, sv = u - fu, v - fv
    su = su * su * (3.0 - 2.0 * su)
    sv = sv * sv * (3.0 - 2.0 * sv)
    iu1 = iu + 1
    if period_u:
        iu, iu1 = iu % period_u, iu1 % period_u
    n00, n10 = _hash01(iu, iv, seed), _hash01(iu1, iv, seed)
    n01, n11 = _hash01(iu, iv + 1, seed), _hash01(iu1, iv + 1, seed)
    a = n00 + su * (n10 - n00)
    b = n01 + su * (n11 - n01)
    return a + sv * (b - a)


def fbm(
    u: np.ndarray,
    v: np.ndarray,
    seed: int,
    freq: float,
    octaves: int,
    footprint_m: np.ndarray,
    gain: float = 0.55,
    period_m: float | None = None,
    aspect: float = 1.0,
) -> np.ndarray:
    """Footprint-filtered fractal value noise in [0, 1] (mean 0.5) of surface coordinates in metres.

    Args:
        u, v: surface coordinates (m).
        seed: texture seed.
        freq: base frequency (cycles per metre along u); octave o has ``freq · 2^o``.
        octaves: number of octaves.
        footprint_m: pixel footprint on the surface (m); octaves with ``f·footprint > 0.25`` fade to 0.5
            and are gone at 0.5 (Nyquist).
        gain: amplitude ratio between octaves.
        period_m: make the noise periodic in u with this period (cylinder circumference: no seam).
        aspect: v frequency = u frequency · aspect (< 1 stretches features along v, e.g. bark streaks).
    """
    total = np.zeros_like(u, dtype=np.float64)
    norm = 0.0
    amp = 1.0
    for o in range(octaves):
        f = freq * 2.0**o
        period = None
        if period_m is not None:
            period = max(1, int(round(f * period_m)))
            f = period / period_m
        w = np.clip(2.0 - 4.0 * f * footprint_m, 0.0, 1.0)
        if np.any(w > 0):
            n = value_noise(u * f, v * (f * aspect), seed * 131 + o, period)
            total += amp * (w * n + (1.0 - w) * 0.5)
        else:
            total += amp * 0.5
        norm += amp
        amp *= gain
    return total / norm


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _mix(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    return a + (b - a) * t[..., None]


# ---------------------------------------------------------------------------------------- materials
def ground_albedo(x: np.ndarray, y: np.ndarray, fp: np.ndarray, seed: int) -> np.ndarray:
    """(n, 3) albedo of the forest floor at world (x, y): grass/dirt patches, detail, stones, leaves."""
    patch = fbm(x, y, seed + 1, 0.12, 3, fp)
    detail = fbm(x, y, seed + 2, 1.0, 5, fp)
    m = _smoothstep(0.42, 0.58, patch)
    dirt = np.array([0.46, 0.37, 0.26])
    grass = np.array([0.30, 0.40, 0.17])
    col = _mix(np.broadcast_to(dirt, (len(x), 3)), np.broadcast_to(grass, (len(x), 3)), m)
    col = col * (0.55 + 0.9 * (detail - 0.5) + 0.45)[:, None]
    # stones: bright spots with sharp rims (corners for detectors), faded out below the pixel size
    fade = np.clip(2.0 - 4.0 * 4.0 * fp, 0.0, 1.0)
    s = value_noise(x * 4.0, y * 4.0, seed + 3)
    stone = _smoothstep(0.80, 0.83, s) * fade
    col = _mix(col, np.broadcast_to(np.array([0.72, 0.70, 0.64]), col.shape), stone)
    lv = value_noise(x * 6.0 + 17.3, y * 6.0 - 5.1, seed + 4)
    leaf = _smoothstep(0.16, 0.12, lv) * fade
    col = _mix(col, np.broadcast_to(np.array([0.12, 0.09, 0.05]), col.shape), leaf)
    return col


def bark_albedo(
    u: np.ndarray, z: np.ndarray, fp: np.ndarray, seed: int, circ_m: float, dark: bool, tint: np.ndarray
) -> np.ndarray:
    """(n, 3) bark at arc length u (m) and height z (m): vertical streaks, cracks, knots.

    ``dark`` is the paper's hard case: dark, low-contrast bark with few strong corners.
    """
    streak = fbm(u, z, seed + 11, 3.0, 4, fp, period_m=circ_m, aspect=0.15)
    grain = fbm(u, z, seed + 12, 4.0, 4, fp, period_m=circ_m)
    fade = np.clip(2.0 - 4.0 * 10.0 * fp, 0.0, 1.0)
    period = max(1, int(round(10.0 * circ_m)))
    crack_n = value_noise(u * period / circ_m, z * 1.6, seed + 13, period)
    crack = _smoothstep(0.22, 0.18, crack_n) * fade
    knot_n = value_noise(u * (max(1, int(round(2.0 * circ_m))) / circ_m), z * 2.0, seed + 14,
                         max(1, int(round(2.0 * circ_m))))
    knot = _smoothstep(0.86, 0.89, knot_n) * np.clip(2.0 - 4.0 * 2.0 * fp, 0.0, 1.0)
    contrast = 0.18 if dark else 0.75
    lum = 1.0 + contrast * ((streak - 0.5) * 1.6 + (grain - 0.5) * 0.8)
    lum = lum * (1.0 - (0.25 if dark else 0.6) * crack) * (1.0 - (0.15 if dark else 0.45) * knot)
    return tint[None, :] * lum[:, None]


def wall_albedo(u: np.ndarray, z: np.ndarray, fp: np.ndarray, seed: int) -> np.ndarray:
    """(n, 3) brick wall at face coordinates u (m, along the face) and z (m): bricks, mortar, dirt."""
    bh, bw, mortar = 0.25, 0.5, 0.025
    row = np.floor(z / bh)
    uu = u + 0.5 * bw * (row % 2)
    col = np.floor(uu / bw)
    fu = uu - col * bw
    fz = z - row * bh
    # mortar coverage, softened by the footprint (antialiased lines)
    soft = np.maximum(fp, 1e-4)
    edge = np.minimum(np.minimum(fu, bw - fu), np.minimum(fz, bh - fz))
    m = 1.0 - _smoothstep(0.0, 1.0, (edge - mortar) / soft + 0.5)
    brick_n = _hash01(col.astype(np.int64), row.astype(np.int64), seed + 21)
    base = np.array([0.55, 0.25, 0.18])
    brick = base[None, :] * (0.65 + 0.7 * brick_n)[:, None]
    dirt = fbm(u, z, seed + 22, 1.5, 4, fp)
    brick = brick * (0.8 + 0.4 * dirt)[:, None]
    mort = np.broadcast_to(np.array([0.75, 0.73, 0.70]), brick.shape)
    # fade the brick pattern to its mean colour when bricks shrink below a few pixels
    far = _smoothstep(0.05, 0.15, fp)
    mean = base * 1.0 * 0.85 + np.array([0.75, 0.73, 0.70]) * 0.15
    return _mix(_mix(brick, mort, m), np.broadcast_to(mean, brick.shape), far)


def pedestrian_albedo(
    u: np.ndarray, z: np.ndarray, fp: np.ndarray, seed: int, circ_m: float, shirt: np.ndarray
) -> np.ndarray:
    """(n, 3) a person as a textured cylinder: trousers, striped shirt with a logo patch, head."""
    n = len(u)
    cloth = fbm(u, z, seed + 31, 6.0, 3, fp, period_m=circ_m)
    trousers = np.array([0.16, 0.19, 0.32])[None, :] * (0.7 + 0.6 * cloth)[:, None]
    stripes = _smoothstep(0.4, 0.6, np.abs(((z / 0.12) % 2.0) - 1.0))
    stripes = 0.5 + (stripes - 0.5) * np.clip(2.0 - 4.0 * (1 / 0.24) * fp, 0.0, 1.0)
    shirt_c = shirt[None, :] * (0.6 + 0.6 * stripes)[:, None] * (0.85 + 0.3 * cloth)[:, None]
    a = (u % circ_m) / circ_m  # 0 at the body's front meridian
    logo = ((np.abs(a - 0.0) < 0.08) | (np.abs(a - 1.0) < 0.08)) & (z > 1.15) & (z < 1.35)
    shirt_c[logo] = np.array([0.92, 0.92, 0.85])
    skin = np.array([0.78, 0.58, 0.46])[None, :] * (0.9 + 0.2 * cloth)[:, None]
    hair = np.array([0.10, 0.07, 0.05])
    out = np.empty((n, 3))
    legs, torso = z < 0.85, (z >= 0.85) & (z < 1.5)
    head = z >= 1.5
    out[legs] = trousers[legs]
    out[torso] = shirt_c[torso]
    out[head] = skin[head]
    back = (a > 0.3) & (a < 0.7)
    out[head & ((z > 1.68) | back)] = hair
    return out


def sky_colour(d_w: np.ndarray) -> np.ndarray:
    """(..., 3) sky gradient from the horizon to the zenith by ray elevation."""
    el = d_w[..., 2] / np.linalg.norm(d_w, axis=-1)
    t = np.clip(el / 0.6, 0.0, 1.0) ** 0.7
    return SKY_HORIZON_RGB + (SKY_ZENITH_RGB - SKY_HORIZON_RGB) * t[..., None]


# ------------------------------------------------------------------------------------------- render
def render(
    cam: CameraModel,
    R_wc: np.ndarray,
    c_w: np.ndarray,
    t_s: float,
    prims: list[Primitive],
    light: Lighting | None,
    world_seed: int = 0,
    return_points: bool = False,
) -> RenderResult:
    """Ray-cast one view.

    Args:
        cam: the camera (intrinsics, distortion, rays).
        R_wc: (3, 3) rotation camera → W.
        c_w: (3,) camera centre in W (m).
        t_s: scene time (s) for moving objects.
        prims: the objects.
        light: lighting; None renders geometry only (depth and ids, no image).
        world_seed: seed of the ground texture.
        return_points: also return the (H, W, 3) hit points in W.

    Returns:
        A :class:`RenderResult`.
    """
    H, W = cam.height, cam.width
    d_w = cam.rays @ R_wc.T
    depth = np.full((H, W), np.inf)
    obj = np.full((H, W), SKY, dtype=np.int16)
    dz = d_w[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = -c_w[2] / dz
    g = (dz < -1e-12) & (tg > _NEAR_M)
    depth[g] = tg[g]
    obj[g] = GROUND
    for k, p in enumerate(prims):
        blk = _screen_block(cam, R_wc, c_w, p.corners_w(t_s))
        if blk is None:
            continue
        th = intersect(p, p.center_at(t_s), c_w, d_w[blk])
        dv, ov = depth[blk], obj[blk]
        closer = th < dv
        if closer.any():
            dv[closer] = th[closer]
            ov[closer] = k + 1
    points = None
    if return_points or light is not None:
        points = c_w + depth[..., None] * d_w
        points[~np.isfinite(depth)] = np.nan
    image = None
    if light is not None:
        image = _shade(cam, d_w, depth, obj, points, t_s, prims, light, world_seed)
    return RenderResult(depth, obj, image, points if return_points else None)


def _shade(cam, d_w, depth, obj, points, t_s, prims, light: Lighting, world_seed: int) -> np.ndarray:
    H, W = depth.shape
    img = sky_colour(d_w).reshape(-1, 3)
    flat = obj.ravel()
    order = np.argsort(flat, kind="stable")
    ids, starts = np.unique(flat[order], return_index=True)
    ends = np.append(starts[1:], len(flat))
    P = points.reshape(-1, 3)
    D = d_w.reshape(-1, 3)
    rng_m = depth.ravel() * np.linalg.norm(D, axis=1)  # range along the ray (m)
    for oid, s, e in zip(ids, starts, ends):
        if oid == SKY:
            continue
        idx = order[s:e]
        p = P[idx]
        dn = D[idx] / np.linalg.norm(D[idx], axis=1, keepdims=True)
        if oid == GROUND:
            normal = np.broadcast_to(np.array([0.0, 0.0, 1.0]), p.shape)
            cos_i = np.abs(dn[:, 2])
            fp = rng_m[idx] / cam.fx / np.maximum(cos_i, 0.08)
            alb = ground_albedo(p[:, 0], p[:, 1], fp, world_seed)
        else:
            prim = prims[oid - 1]
            c = prim.center_at(t_s)
            if prim.kind == "cylinder":
                rel = p[:, :2] - c
                normal = np.column_stack([rel / prim.radius_m, np.zeros(len(p))])
                ang = np.arctan2(rel[:, 1], rel[:, 0]) - prim.yaw_rad
                circ = 2.0 * np.pi * prim.radius_m
                u = (ang % (2.0 * np.pi)) * prim.radius_m
                cos_i = np.abs(np.sum(normal * dn, axis=1))
                fp = rng_m[idx] / cam.fx / np.maximum(cos_i, 0.15)
                if prim.material == "pedestrian":
                    alb = pedestrian_albedo(u, p[:, 2], fp, prim.tex_seed, circ, np.asarray(prim.colour))
                else:
                    alb = bark_albedo(u, p[:, 2], fp, prim.tex_seed, circ, prim.material == "bark_dark",
                                      np.asarray(prim.colour))
            else:
                cy_, sy_ = np.cos(prim.yaw_rad), np.sin(prim.yaw_rad)
                rel = p[:, :2] - c
                lx = cy_ * rel[:, 0] + sy_ * rel[:, 1]
                ly = -sy_ * rel[:, 0] + cy_ * rel[:, 1]
                on_x = np.abs(np.abs(lx) - prim.radius_m) < np.abs(np.abs(ly) - prim.half_width_m)
                nl = np.where(on_x[:, None], np.column_stack([np.sign(lx), np.zeros(len(p))]),
                              np.column_stack([np.zeros(len(p)), np.sign(ly)]))
                normal = np.column_stack([cy_ * nl[:, 0] - sy_ * nl[:, 1], sy_ * nl[:, 0] + cy_ * nl[:, 1],
                                          np.zeros(len(p))])
                u = np.where(on_x, ly * np.sign(lx), lx * -np.sign(ly)) + 100.0 * on_x
                cos_i = np.abs(np.sum(normal * dn, axis=1))
                fp = rng_m[idx] / cam.fx / np.maximum(cos_i, 0.15)
                alb = wall_albedo(u, p[:, 2], fp, prim.tex_seed)
        lam = np.clip(normal @ light.sun_w, 0.0, None)
        img[idx] = alb * (light.ambient + (1.0 - light.ambient) * lam)[:, None]
    return np.clip(img, 0.0, 1.0).reshape(H, W, 3)
