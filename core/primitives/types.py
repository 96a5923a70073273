"""Roof primitives: what primitive fitting finds and boundaries/models consume."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict

import numpy as np

PLANE = "plane"
CYLINDER = "cylinder"
SPHERE = "sphere"


@dataclass
class RoofPrimitive:
    """One fitted roof primitive of one building.

    params by kind (all in the cloud's map coordinates, metres):
      plane:    normal (3,) unit with normal[2] >= 0, d: normal . p + d = 0
      cylinder: axis_point (3,), axis_dir (3,) unit, radius, t_min, t_max
                (extent of the inliers along the axis from axis_point)
      sphere:   center (3,), radius
    """
    primitive_id: int
    building_id: int
    kind: str                 # PLANE, CYLINDER or SPHERE
    roof_shape: int           # 0 flat, 1 sloped, 2 cylindrical, 3 spherical
    params: Dict[str, object]
    n_inliers: int
    rmse_m: float
    level: int = 0            # pyramid level the primitive was found on
    slope_deg: float = 0.0
    azimuth_deg: float = 0.0  # downslope direction, clockwise from grid north
    extra: Dict[str, object] = field(default_factory=dict)

    def distance(self, xyz: np.ndarray) -> np.ndarray:
        """Unsigned distance of points to the primitive's surface."""
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        p = self.params
        if self.kind == PLANE:
            return np.abs(xyz @ np.asarray(p["normal"]) + float(p["d"]))
        if self.kind == CYLINDER:
            a = np.asarray(p["axis_dir"])
            v = xyz - np.asarray(p["axis_point"])
            radial = v - np.outer(v @ a, a)
            return np.abs(np.linalg.norm(radial, axis=1) - float(p["radius"]))
        if self.kind == SPHERE:
            return np.abs(np.linalg.norm(xyz - np.asarray(p["center"]), axis=1) - float(p["radius"]))
        raise ValueError(f"Unknown primitive kind {self.kind!r}")

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """Roof height of the primitive's upper surface above each (x, y); NaN where it has none."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        p = self.params
        if self.kind == PLANE:
            n = np.asarray(p["normal"], dtype=np.float64)
            if abs(n[2]) < 1e-6:
                return np.full(len(xy), np.nan)
            return -(xy @ n[:2] + float(p["d"])) / n[2]
        if self.kind == SPHERE:
            c = np.asarray(p["center"], dtype=np.float64)
            r2 = float(p["radius"]) ** 2 - np.sum((xy - c[:2]) ** 2, axis=1)
            return np.where(r2 >= 0, c[2] + np.sqrt(np.maximum(r2, 0)), np.nan)
        if self.kind == CYLINDER:
            a = np.asarray(p["axis_dir"], dtype=np.float64)
            q = np.asarray(p["axis_point"], dtype=np.float64)
            # Horizontal-ish axis: distance in plan from the axis line gives the height on the arc.
            ah = a[:2] / max(np.linalg.norm(a[:2]), 1e-12)
            v = xy - q[:2]
            t = v @ ah
            across = v - np.outer(t, ah)
            r2 = float(p["radius"]) ** 2 - np.sum(across ** 2, axis=1)
            z_axis = q[2] + t * (a[2] / max(np.linalg.norm(a[:2]), 1e-12))
            return np.where(r2 >= 0, z_axis + np.sqrt(np.maximum(r2, 0)), np.nan)
        raise ValueError(f"Unknown primitive kind {self.kind!r}")


def plane_slope_azimuth(normal) -> tuple:
    """Slope (degrees from horizontal) and downslope azimuth (degrees clockwise from north)."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    if n[2] < 0:
        n = -n
    slope = float(np.degrees(np.arccos(np.clip(n[2], -1.0, 1.0))))
    azimuth = float(np.degrees(np.arctan2(n[0], n[1])) % 360.0) if slope > 1e-6 else 0.0
    return slope, azimuth
