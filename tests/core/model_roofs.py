"""Hand-made buildings with known primitives for the boundary, topology and model tests.

Tests get it as the `model_roofs` fixture of tests/conftest.py (in importlib mode, tests are no package).
Each roof: a list of (primitive, plan polygon of its face); points are sampled on a jittered grid
over the faces, each point labelled with its face's primitive.
"""
from __future__ import annotations

import numpy as np
from affine import Affine
from shapely.geometry import Point, Polygon, box

from roofrecon.core.primitives.types import CYLINDER, PLANE, SPHERE, RoofPrimitive, plane_slope_azimuth
from roofrecon.core.raster import Raster

GROUND_Z = 10.0


def plane(pid: int, bid: int, c0: float, cx: float, cy: float, n: int = 100) -> RoofPrimitive:
    """The plane z = c0 + cx x + cy y."""
    normal = np.array([-cx, -cy, 1.0])
    norm = np.linalg.norm(normal)
    slope, azimuth = plane_slope_azimuth(normal)
    return RoofPrimitive(pid, bid, PLANE, 0 if slope < 5 else 1, {"normal": normal / norm, "d": -c0 / norm},
                         n, 0.05, slope_deg=slope, azimuth_deg=azimuth)


def gable(bid=0, x0=0.0, y0=0.0, length=12.0, width=8.0, eave=16.0, slope_deg=30.0, pid=0):
    t = np.tan(np.radians(slope_deg))
    ym = y0 + width / 2
    a = plane(pid, bid, eave - t * y0, 0.0, t)                 # rises towards the ridge
    b = plane(pid + 1, bid, eave + t * (y0 + width), 0.0, -t)
    return [(a, box(x0, y0, x0 + length, ym)), (b, box(x0, ym, x0 + length, y0 + width))]


def hip(bid=0, x0=0.0, y0=0.0, length=14.0, width=10.0, eave=16.0, slope_deg=30.0, pid=0):
    t = np.tan(np.radians(slope_deg))
    x1, y1 = x0 + length, y0 + width
    h = width / 2
    south = plane(pid, bid, eave - t * y0, 0.0, t)
    north = plane(pid + 1, bid, eave + t * y1, 0.0, -t)
    west = plane(pid + 2, bid, eave - t * x0, t, 0.0)
    east = plane(pid + 3, bid, eave + t * x1, -t, 0.0)
    polys = [Polygon([(x0, y0), (x1, y0), (x1 - h, y0 + h), (x0 + h, y0 + h)]),
             Polygon([(x0, y1), (x0 + h, y0 + h), (x1 - h, y0 + h), (x1, y1)]),
             Polygon([(x0, y0), (x0 + h, y0 + h), (x0, y1)]),
             Polygon([(x1, y0), (x1, y1), (x1 - h, y0 + h)])]
    return list(zip([south, north, west, east], polys))


def stepped_flat(bid=0, x0=0.0, y0=0.0, pid=0):
    low = plane(pid, bid, 15.0, 0.0, 0.0)
    high = plane(pid + 1, bid, 19.0, 0.0, 0.0)
    return [(low, box(x0, y0, x0 + 10, y0 + 10)), (high, box(x0 + 10, y0, x0 + 16, y0 + 10))]


def courtyard(bid=0, x0=0.0, y0=0.0, pid=0):
    flat = plane(pid, bid, 14.0, 0.0, 0.0)
    return [(flat, box(x0, y0, x0 + 20, y0 + 20).difference(box(x0 + 7, y0 + 7, x0 + 13, y0 + 13)))]


def vault(bid=0, x0=0.0, y0=0.0, length=12.0, width=8.0, eave=14.0, pid=0):
    r = width / 2
    cyl = RoofPrimitive(pid, bid, CYLINDER, 2, {"axis_point": np.array([x0, y0 + r, eave]),
                                              "axis_dir": np.array([1.0, 0.0, 0.0]), "radius": r,
                                              "t_min": 0.0, "t_max": length}, 100, 0.05)
    return [(cyl, box(x0, y0 + 0.3, x0 + length, y0 + width - 0.3))]


def dome(bid=0, cx=5.0, cy=5.0, radius=5.0, base=12.0, pid=0):
    sph = RoofPrimitive(pid, bid, SPHERE, 3, {"center": np.array([cx, cy, base]), "radius": radius}, 100, 0.05)
    return [(sph, Point(cx, cy).buffer(radius - 0.4, 32))]


def sample_points(faces, spacing_m=0.5, noise_m=0.05, seed=0, bid=None):
    """Points on a jittered grid over the faces: xyz, primitive index into `faces` per point."""
    rng = np.random.default_rng(seed)
    xyz, label = [], []
    for k, (prim, poly) in enumerate(faces):
        xmin, ymin, xmax, ymax = poly.bounds
        g = np.mgrid[xmin:xmax:spacing_m, ymin:ymax:spacing_m].reshape(2, -1).T
        g = g + rng.uniform(0, spacing_m, g.shape)
        g = g[[poly.contains(Point(p)) for p in g]]
        z = prim.height_at(g) + rng.normal(0, noise_m, len(g))
        ok = np.isfinite(z)
        xyz.append(np.column_stack([g[ok], z[ok]]))
        label.append(np.full(int(ok.sum()), k))
    return np.concatenate(xyz), np.concatenate(label)


def flat_dtm(bounds=(-20.0, -20.0, 60.0, 60.0), cell=1.0, z=GROUND_Z) -> Raster:
    xmin, ymin, xmax, ymax = bounds
    cols, rows = int((xmax - xmin) / cell), int((ymax - ymin) / cell)
    return Raster(np.full((rows, cols), z, np.float32), Affine(cell, 0, xmin, 0, -cell, ymax), None, -9999.0)


def scene(names=("gable", "hip", "stepped_flat", "vault", "dome", "courtyard"), spacing_m=0.5,
          noise_m=0.05, seed=0):
    """Several buildings side by side: xyz, cluster_id, primitive_id, primitives, truth faces."""
    makers = {"gable": gable, "hip": hip, "stepped_flat": stepped_flat, "vault": vault, "dome": dome,
              "courtyard": courtyard}
    xyz, cid, pid, prims, truth = [], [], [], [], {}
    next_pid = 0
    for bid, name in enumerate(names):
        ox, oy = 25.0 * (bid % 3), 25.0 * (bid // 3)
        if name == "dome":
            faces = dome(bid, cx=ox + 5, cy=oy + 5, pid=next_pid)
        else:
            faces = makers[name](bid, x0=ox, y0=oy, pid=next_pid)
        pts, lab = sample_points(faces, spacing_m, noise_m, seed + bid)
        xyz.append(pts)
        cid.append(np.full(len(pts), bid, np.int32))
        pid.append(np.array([faces[k][0].primitive_id for k in lab], np.int32))
        for prim, _ in faces:
            prim.n_inliers = int(np.sum(pid[-1] == prim.primitive_id))
        prims.extend(p for p, _ in faces)
        truth[bid] = faces
        next_pid += len(faces)
    return np.concatenate(xyz), np.concatenate(cid), np.concatenate(pid), prims, truth
