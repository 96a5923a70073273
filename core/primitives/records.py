"""Roof primitives as flat attribute records (a vector layer's fields, a JSON sidecar) and back,
and a least-squares refit from labelled points when no record is at hand."""
from __future__ import annotations

import json
from typing import Dict, List, Mapping, Optional

import numpy as np

from .types import CYLINDER, PLANE, SPHERE, RoofPrimitive, plane_slope_azimuth

_VECTORS = {"normal": 3, "axis_point": 3, "axis_dir": 3, "center": 3}
_SCALARS = ("d", "radius", "t_min", "t_max")
_KINDS = {PLANE: PLANE, CYLINDER: CYLINDER, SPHERE: SPHERE, "flat": PLANE, "sloped": PLANE,
          "cylindrical": CYLINDER, "spherical": SPHERE}


def primitive_record(p: RoofPrimitive) -> Dict[str, object]:
    """Plain JSON-able record: the dataclass fields, params as a JSON string and as flat fields."""
    params = {k: (np.asarray(v, dtype=float).tolist() if np.ndim(v) else float(v)) for k, v in p.params.items()}
    rec: Dict[str, object] = {"primitive_id": int(p.primitive_id), "building_id": int(p.building_id),
                              "kind": p.kind, "roof_shape": int(p.roof_shape), "n_inliers": int(p.n_inliers),
                              "rmse_m": float(p.rmse_m), "level": int(p.level), "slope_deg": float(p.slope_deg),
                              "azimuth_deg": float(p.azimuth_deg), "params": json.dumps(params),
                              "evidence": json.dumps({k: (round(float(v), 4) if isinstance(v, (float, np.floating)) else v)
                                                      for k, v in p.extra.items()})}
    for name, value in params.items():
        if isinstance(value, list):
            rec.update({f"{name}_{axis}": v for axis, v in zip("xyz", value)})
        else:
            rec[name] = value
    return rec


def _get(rec: Mapping[str, object], *names, default=None):
    for n in names:
        if n in rec and rec[n] is not None and rec[n] != "":
            return rec[n]
    return default


def primitive_from_record(rec: Mapping[str, object]) -> Optional[RoofPrimitive]:
    """A RoofPrimitive from a record with a JSON `params` field or flat fields (normal_x, ..., d);
    None when the record does not describe a primitive."""
    kind = _KINDS.get(str(_get(rec, "kind", "primitive", "type", default="")).lower())
    params: Dict[str, object] = {}
    raw = _get(rec, "params", "parameters")
    if raw is not None:
        try:
            params = dict(json.loads(raw) if isinstance(raw, str) else raw)
        except (ValueError, TypeError):
            params = {}
    for name, n in _VECTORS.items():
        if name not in params and all(_get(rec, f"{name}_{a}") is not None for a in "xyz"[:n]):
            params[name] = [float(rec[f"{name}_{a}"]) for a in "xyz"[:n]]
    for name in _SCALARS:
        if name not in params and _get(rec, name) is not None:
            params[name] = float(_get(rec, name))
    params = {k: (np.asarray(v, dtype=float) if isinstance(v, (list, tuple)) else v) for k, v in params.items()}
    if kind is None:
        kind = PLANE if "normal" in params else SPHERE if "center" in params else CYLINDER if "axis_dir" in params else None
    required = {PLANE: ("normal", "d"), CYLINDER: ("axis_point", "axis_dir", "radius"), SPHERE: ("center", "radius")}
    pid, bid = _get(rec, "primitive_id", "id"), _get(rec, "building_id", "cluster_id")
    if kind is None or pid is None or bid is None or any(k not in params for k in required[kind]):
        return None
    if kind == CYLINDER:
        params.setdefault("t_min", 0.0)
        params.setdefault("t_max", 0.0)
    shape = _get(rec, "roof_shape", "shape_id")
    if shape is None or not str(shape).lstrip("-").isdigit():
        shape = {PLANE: 1, CYLINDER: 2, SPHERE: 3}[kind]
    return RoofPrimitive(int(pid), int(bid), kind, int(shape), params, int(_get(rec, "n_inliers", "n_points", default=0)),
                         float(_get(rec, "rmse_m", default=0.0)), int(_get(rec, "level", default=0)),
                         float(_get(rec, "slope_deg", default=0.0)), float(_get(rec, "azimuth_deg", default=0.0)))


def refit_primitives(xyz: np.ndarray, cluster_id: np.ndarray, primitive_id: np.ndarray,
                     roof_shape: Optional[np.ndarray] = None, min_points: int = 3) -> List[RoofPrimitive]:
    """Least-squares primitives for every primitive_id >= 0 of labelled points (no record needed):
    planes by SVD, spheres algebraically, cylinders as a circle across their main plan direction."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    out = []
    for pid in np.unique(primitive_id[primitive_id >= 0]):  # loop over primitives
        sel = primitive_id == pid
        if sel.sum() < min_points:
            continue
        pts = xyz[sel]
        bid = int(np.bincount(cluster_id[sel][cluster_id[sel] >= 0]).argmax()) if np.any(cluster_id[sel] >= 0) else -1
        shape = int(np.bincount(roof_shape[sel][roof_shape[sel] < 4]).argmax()) \
            if roof_shape is not None and np.any(roof_shape[sel] < 4) else 1
        prim = _fit(int(pid), bid, shape, pts)
        if prim is not None:
            out.append(prim)
    return out


def _fit(pid: int, bid: int, shape: int, pts: np.ndarray) -> Optional[RoofPrimitive]:
    c = pts.mean(axis=0)
    q = pts - c
    if shape == 3 and len(pts) >= 4:
        a = np.column_stack([2 * q, np.ones(len(q))])
        sol = np.linalg.lstsq(a, np.sum(q ** 2, axis=1), rcond=None)[0]
        r = float(np.sqrt(max(sol[3] + sol[:3] @ sol[:3], 0.0)))
        prim = RoofPrimitive(pid, bid, SPHERE, 3, {"center": c + sol[:3], "radius": r}, len(pts), 0.0)
    elif shape == 2 and len(pts) >= 4:
        w, v = np.linalg.eigh(np.cov(q[:, :2].T))
        axis = np.array([v[0, 1], v[1, 1], 0.0])
        across = np.array([-axis[1], axis[0], 0.0])
        u, z = q @ across, q[:, 2]
        a = np.column_stack([2 * u, 2 * z, np.ones(len(u))])
        sol = np.linalg.lstsq(a, u ** 2 + z ** 2, rcond=None)[0]
        r = float(np.sqrt(max(sol[2] + sol[0] ** 2 + sol[1] ** 2, 0.0)))
        t = q @ axis
        prim = RoofPrimitive(pid, bid, CYLINDER, 2, {"axis_point": c + sol[0] * across + [0, 0, sol[1]],
                                                     "axis_dir": axis, "radius": r, "t_min": float(t.min()),
                                                     "t_max": float(t.max())}, len(pts), 0.0)
    else:
        n = np.linalg.svd(q, full_matrices=False)[2][-1]
        n = -n if n[2] < 0 else n
        slope, azimuth = plane_slope_azimuth(n)
        prim = RoofPrimitive(pid, bid, PLANE, 0 if slope < 5 else 1, {"normal": n, "d": float(-n @ c)},
                             len(pts), 0.0, slope_deg=slope, azimuth_deg=azimuth)
    prim.rmse_m = float(np.sqrt(np.mean(prim.distance(pts) ** 2)))
    return prim if np.isfinite(prim.rmse_m) else None
