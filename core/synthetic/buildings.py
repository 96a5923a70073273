"""Truth buildings of the synthetic scene: footprints and roofs of every kind the method covers.

A roof is built in the building's own frame (u along the length, v across, metres, heights above
the building's ground) from components: "wings" (a rectangle whose roof is the lowest of its planes:
a gable is the lower of two planes, a hip of four), curved pieces (barrel vaults, domes) and clutter
(parapets, HVAC boxes). The roof is the highest component over each plan point, so L/T-shaped
buildings get their valleys from the same rule. Face polygons follow from the same envelope.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import numpy as np
from shapely import affinity
from shapely.geometry import Point, Polygon, box
from shapely.ops import unary_union

ROOF_KINDS = ("flat", "shed", "gable", "hip", "multi_plane", "vault", "dome")
from ..thresholds import FLAT_ROOF_MAX_SLOPE_DEG as FLAT_MAX_SLOPE_DEG  # the labels of the truth
_BIG = 1.0e4


@dataclass
class TruthBuilding:
    building_id: int            # 0..B-1
    roof_kind: str              # one of ROOF_KINDS
    footprint: Polygon          # plan view, map coords
    ground_z_m: float
    eave_z_m: float             # absolute height of the lowest roof edge
    top_z_m: float              # absolute height of the highest roof point (parapets, clutter included)
    roof_shapes: tuple          # roof shape labels present (0 flat, 1 sloped, 2 cylindrical, 3 spherical)
    faces: list                 # {"plane_id", "kind", "roof_shape", "polygon", "params"} per roof surface


@dataclass
class _Face:
    kind: str                   # "plane", "cylinder", "sphere"
    coef: Tuple[float, ...]     # plane: (alpha, beta, gamma) of z = alpha u + beta v + gamma
                                # cylinder: (v_axis, z_axis, radius, u0, u1); sphere: (u_c, v_c, z_c, radius)
    domain: Polygon             # plan region in the building frame (curved faces)


@dataclass
class RoofModel:
    """A building in its own frame; `place` puts it on the map."""
    kind: str
    faces: List[_Face] = field(default_factory=list)
    wings: List[Tuple[Tuple[float, float, float, float], List[int]]] = field(default_factory=list)
    curved: List[int] = field(default_factory=list)          # face indices of cylinders and spheres
    clutter: List[Tuple[Tuple[float, float, float, float], float, float]] = field(default_factory=list)
    eave_m: float = 0.0
    top_m: float = 0.0
    # placement (scene-local coordinates)
    cx: float = 0.0
    cy: float = 0.0
    angle: float = 0.0
    ground_z: float = 0.0

    # ---- construction -------------------------------------------------------------------------
    def add_wing(self, rect, planes) -> None:
        ids = []
        for coef in planes:
            self.faces.append(_Face("plane", tuple(float(c) for c in coef), box(*_rect_box(rect))))
            ids.append(len(self.faces) - 1)
        self.wings.append((tuple(float(r) for r in rect), ids))

    def add_curved(self, kind: str, coef, domain: Polygon) -> None:
        self.faces.append(_Face(kind, tuple(float(c) for c in coef), domain))
        self.curved.append(len(self.faces) - 1)

    # ---- geometry in the building frame ---------------------------------------------------------
    def footprint_local(self) -> Polygon:
        parts = [box(*_rect_box(rect)) for rect, _ in self.wings]
        parts += [self.faces[i].domain for i in self.curved]
        return unary_union(parts).buffer(0)

    def to_local(self, x: np.ndarray, y: np.ndarray):
        c, s = np.cos(self.angle), np.sin(self.angle)
        dx, dy = x - self.cx, y - self.cy
        return dx * c + dy * s, -dx * s + dy * c

    def evaluate(self, u: np.ndarray, v: np.ndarray):
        """Roof height above the building's ground, face index (-1 on clutter or outside),
        clutter flag and inside flag at frame coordinates."""
        best = np.full(u.shape, -np.inf)
        face = np.full(u.shape, -1, np.int64)
        for rect, ids in self.wings:
            inside = (u >= rect[0]) & (u <= rect[1]) & (v >= rect[2]) & (v <= rect[3])
            heights = np.stack([_plane_height(self.faces[i].coef, u, v) for i in ids])
            low = heights.argmin(axis=0)
            z = np.take_along_axis(heights, low[None], 0)[0]
            upd = inside & (z > best)
            best[upd] = z[upd]
            face[upd] = np.asarray(ids)[low[upd]]
        for i in self.curved:
            z = _curved_height(self.faces[i], u, v)
            upd = np.isfinite(z) & (z > best)
            best[upd] = z[upd]
            face[upd] = i
        inside = np.isfinite(best)
        clutter = np.zeros(u.shape, bool)
        for rect, z_top, ring in self.clutter:
            hit = (u >= rect[0]) & (u <= rect[1]) & (v >= rect[2]) & (v <= rect[3]) & inside
            if ring > 0:
                hit &= ~((u >= rect[0] + ring) & (u <= rect[1] - ring)
                         & (v >= rect[2] + ring) & (v <= rect[3] - ring))
            upd = hit & (z_top > best)
            best[upd] = z_top
            clutter |= upd
        face[clutter] = -1
        return best, face, clutter, inside

    def face_polygons_local(self) -> List[Polygon]:
        """Plan region of each face: where it is the visible roof surface."""
        polys: List[Optional[Polygon]] = [None] * len(self.faces)
        curved_union = unary_union([self.faces[i].domain for i in self.curved]) if self.curved else None
        for w, (rect, ids) in enumerate(self.wings):
            for p in ids:
                region = box(*_rect_box(rect))
                for q in ids:
                    if q != p:
                        region = region.intersection(_below(self.faces[p].coef, self.faces[q].coef))
                for w2, (rect2, ids2) in enumerate(self.wings):
                    if w2 == w:
                        continue
                    higher = box(*_rect_box(rect2))
                    for q in ids2:
                        higher = higher.intersection(_below(self.faces[p].coef, self.faces[q].coef))
                    # the earlier wing wins ties in evaluate(); subtract only strictly higher ones
                    if not higher.is_empty and higher.area > 1e-9:
                        region = region.difference(higher)
                if curved_union is not None:
                    region = region.difference(curved_union)
                polys[p] = _largest_polygon(region)
        for i in self.curved:
            polys[i] = _largest_polygon(self.faces[i].domain)
        return polys

    # ---- map placement --------------------------------------------------------------------------
    def to_map(self, geom, origin):
        c, s = np.cos(self.angle), np.sin(self.angle)
        return affinity.affine_transform(geom, [c, -s, s, c, origin[0] + self.cx, origin[1] + self.cy])

    def face_params(self, index: int, origin) -> dict:
        """Face parameters in map coordinates with the keys of core/primitives/types.py RoofPrimitive."""
        f = self.faces[index]
        c, s = np.cos(self.angle), np.sin(self.angle)
        X, Y = origin[0] + self.cx, origin[1] + self.cy
        if f.kind == "plane":
            alpha, beta, gamma = f.coef
            a, b = alpha * c - beta * s, alpha * s + beta * c
            c0 = gamma + self.ground_z - a * X - b * Y
            norm = np.sqrt(a * a + b * b + 1.0)
            return {"normal": np.array([-a, -b, 1.0]) / norm, "d": float(-c0 / norm)}
        if f.kind == "cylinder":
            v_axis, z_axis, radius, u0, u1 = f.coef
            point = np.array([X - v_axis * s, Y + v_axis * c, z_axis + self.ground_z])
            return {"axis_point": point, "axis_dir": np.array([c, s, 0.0]), "radius": float(radius),
                    "t_min": float(u0), "t_max": float(u1)}
        uc, vc, zc, radius = f.coef
        centre = np.array([X + uc * c - vc * s, Y + uc * s + vc * c, zc + self.ground_z])
        return {"center": centre, "radius": float(radius)}


def face_roof_shape(face: _Face) -> int:
    if face.kind == "cylinder":
        return 2
    if face.kind == "sphere":
        return 3
    alpha, beta, _ = face.coef
    slope = np.degrees(np.arctan(np.hypot(alpha, beta)))
    return 0 if slope < FLAT_MAX_SLOPE_DEG else 1


def _rect_box(rect):
    u0, u1, v0, v1 = rect
    return (u0, v0, u1, v1)


def _plane_height(coef, u, v):
    return coef[0] * u + coef[1] * v + coef[2]


def _curved_height(face: _Face, u, v):
    if face.kind == "cylinder":
        v_axis, z_axis, radius, u0, u1 = face.coef
        half = _cylinder_half_width(face)
        r2 = radius ** 2 - (v - v_axis) ** 2
        ok = (u >= u0) & (u <= u1) & (np.abs(v - v_axis) <= half) & (r2 >= 0)
        return np.where(ok, z_axis + np.sqrt(np.maximum(r2, 0.0)), np.nan)
    uc, vc, zc, radius = face.coef
    bounds = face.domain.bounds
    a = 0.5 * (bounds[2] - bounds[0])
    d2 = (u - uc) ** 2 + (v - vc) ** 2
    ok = d2 <= a * a
    return np.where(ok, zc + np.sqrt(np.maximum(radius ** 2 - d2, 0.0)), np.nan)


def _cylinder_half_width(face: _Face) -> float:
    b = face.domain.bounds
    return 0.5 * (b[3] - b[1])


def _below(p, q) -> Polygon:
    """Half-plane of the frame where plane p is not above plane q (z_p - z_q <= 0)."""
    a, b, c = p[0] - q[0], p[1] - q[1], p[2] - q[2]
    norm = np.hypot(a, b)
    if norm < 1e-12:
        return box(-_BIG, -_BIG, _BIG, _BIG) if c <= 0 else Polygon()
    n = np.array([a, b]) / norm
    t = np.array([-n[1], n[0]])
    p0 = -c / norm * n
    corners = [p0 + _BIG * t, p0 - _BIG * t, p0 - _BIG * t - _BIG * n, p0 + _BIG * t - _BIG * n]
    return Polygon([tuple(x) for x in corners])


def _largest_polygon(geom) -> Polygon:
    if geom is None or geom.is_empty:
        return Polygon()
    if geom.geom_type == "Polygon":
        return geom
    polys = [g for g in getattr(geom, "geoms", []) if g.geom_type == "Polygon"]
    return max(polys, key=lambda g: g.area) if polys else Polygon()


def disc(uc: float, vc: float, radius: float) -> Polygon:
    return Point(uc, vc).buffer(radius, 32)


# ---- roof kinds ---------------------------------------------------------------------------------

def design_roof(kind: str, length_m: float, width_m: float, eave_m: float,
                rng: np.random.Generator) -> RoofModel:
    """A roof of `kind` on a length x width footprint (length >= width), eave above ground."""
    L, W = max(length_m, width_m), min(length_m, width_m)
    m = RoofModel(kind, eave_m=eave_m)
    rect = (-L / 2, L / 2, -W / 2, W / 2)
    if kind == "flat":
        m.add_wing(rect, [(0.0, 0.0, eave_m)])
        m.top_m = eave_m
        _add_flat_clutter(m, rect, rng)
    elif kind == "shed":
        t = np.tan(np.radians(rng.uniform(8.0, 18.0)))
        m.add_wing(rect, [(0.0, t, eave_m + t * W / 2)])
        m.top_m = eave_m + t * W
    elif kind == "gable":
        t = np.tan(np.radians(rng.uniform(20.0, 40.0)))
        top = eave_m + t * W / 2
        m.add_wing(rect, [(0.0, -t, top), (0.0, t, top)])
        m.top_m = top
    elif kind == "hip":
        t = np.tan(np.radians(rng.uniform(18.0, 35.0)))
        m.add_wing(rect, [(0.0, -t, eave_m + t * W / 2), (0.0, t, eave_m + t * W / 2),
                          (-t, 0.0, eave_m + t * L / 2), (t, 0.0, eave_m + t * L / 2)])
        m.top_m = eave_m + t * W / 2
    elif kind == "multi_plane":
        _design_l_or_t(m, L, W, eave_m, rng)
    elif kind == "vault":
        _design_vault(m, L, W, eave_m, rng)
    elif kind == "dome":
        _design_dome(m, L, W, eave_m, rng)
    else:
        raise ValueError(f"Unknown roof kind {kind!r}")
    return m


def _add_flat_clutter(m: RoofModel, rect, rng) -> None:
    L, W = rect[1] - rect[0], rect[3] - rect[2]
    if min(L, W) < 6.0:
        return
    if rng.random() < 0.75:
        m.clutter.append((rect, m.eave_m + rng.uniform(0.5, 1.1), 0.4))
    n = int(rng.integers(1, 2 + min(int(L * W / 120.0), 5)))
    for _ in range(n):  # HVAC boxes and stair housings
        a, b = rng.uniform(1.2, 4.0), rng.uniform(1.2, 3.0)
        if a > L - 3.0 or b > W - 3.0:
            continue
        u0 = rng.uniform(rect[0] + 1.5, rect[1] - 1.5 - a)
        v0 = rng.uniform(rect[2] + 1.5, rect[3] - 1.5 - b)
        z = m.eave_m + rng.uniform(0.8, 2.5)
        m.clutter.append(((u0, u0 + a, v0, v0 + b), z, 0.0))
    m.top_m = max([m.eave_m] + [c[1] for c in m.clutter])


def _design_l_or_t(m: RoofModel, L, W, eave, rng) -> None:
    t = np.tan(np.radians(rng.uniform(20.0, 35.0)))
    W2 = W * rng.uniform(0.6, 1.0)
    E = rng.uniform(0.35, 0.8) * W + 2.0
    uc = L / 2 - W2 / 2 if rng.random() < 0.5 else rng.uniform(-0.2, 0.2) * L  # L or T
    top, top2 = eave + t * W / 2, eave + t * W2 / 2
    # centre the bounding box on the frame origin in v
    off = E / 2
    m.add_wing((-L / 2, L / 2, -W / 2 - off, W / 2 - off),
               [(0.0, -t, top - t * off), (0.0, t, top + t * off)])
    m.add_wing((uc - W2 / 2, uc + W2 / 2, -off, W / 2 + E - off),
               [(-t, 0.0, top2 + t * uc), (t, 0.0, top2 - t * uc)])
    m.top_m = top


def _design_vault(m: RoofModel, L, W, eave, rng) -> None:
    nb = 1 if W < 16.0 else int(rng.integers(1, 4))
    wb = W / nb
    phi = np.radians(rng.uniform(50.0, 90.0))
    radius = (wb / 2) / np.sin(phi)
    z_axis = eave - radius * np.cos(phi)
    for i in range(nb):
        v0, v1 = -W / 2 + i * wb, -W / 2 + (i + 1) * wb  # shared edges: the union stays one polygon
        m.add_curved("cylinder", (0.5 * (v0 + v1), z_axis, radius, -L / 2, L / 2), box(-L / 2, v0, L / 2, v1))
    m.top_m = z_axis + radius


def _design_dome(m: RoofModel, L, W, eave, rng) -> None:
    phi = np.radians(rng.uniform(55.0, 90.0))
    if W < 10.0 or rng.random() < 0.5:  # a round building under a dome
        a = W / 2
    else:  # a dome on a flat roof
        a = W * rng.uniform(0.3, 0.42)
        m.add_wing((-L / 2, L / 2, -W / 2, W / 2), [(0.0, 0.0, eave)])
    radius = a / np.sin(phi)
    zc = eave - radius * np.cos(phi)
    m.add_curved("sphere", (0.0, 0.0, zc, radius), disc(0.0, 0.0, a))
    m.top_m = zc + radius
