"""Rendering building models back to a DSM and a building mask (the paper's section 5.4 evaluation).

A cell takes the highest model surface above its centre: each triangle is
tested against the cell centres of its bounding box with barycentric
coordinates, in chunks of triangles so memory stays bounded. Vertical faces
(walls) cover no cell centre and are skipped. Polygon faces (a building layer
read back) are triangulated as the models are (core/models/triangulation.py).
"""
from __future__ import annotations

from typing import Dict, Optional, Sequence, Tuple, Union

import numpy as np
from affine import Affine

from ..errors import RoofReconError
from ..models.triangulation import triangulate_polygons
from ..progress import NO_PROGRESS, Progress

MAX_PAIRS_PER_CHUNK = 2_000_000   # (triangle, cell) tests held in memory at once
NO_BUILDING = -1                  # id raster value of a cell no model covers (building ids start at 0)
_EPS = 1e-9


def _to_pixels(triangles: np.ndarray, transform: Affine) -> np.ndarray:
    """Triangle vertices in fractional (col, row) pixel coordinates."""
    inv = ~transform
    x, y = triangles[..., 0], triangles[..., 1]
    return np.stack([inv.a * x + inv.b * y + inv.c, inv.d * x + inv.e * y + inv.f], axis=-1)


def _chunks(n_cells: np.ndarray, limit: int):
    """Slices of consecutive triangles whose bbox cell counts sum to about `limit`."""
    start, total = 0, np.cumsum(n_cells)
    while start < len(n_cells):
        base = total[start - 1] if start else 0
        stop = max(int(np.searchsorted(total, base + limit, side="right")), start + 1)
        yield slice(start, stop)
        start = stop


def _cover(pix: np.ndarray, z: np.ndarray, ids: np.ndarray, shape: Tuple[int, int]):
    """(flat cell index, z, id) of every cell centre inside one of the given triangles."""
    rows, cols = shape
    c0 = np.clip(np.ceil(pix[:, :, 0].min(1) - 0.5), 0, cols).astype(np.int64)
    c1 = np.clip(np.floor(pix[:, :, 0].max(1) - 0.5), -1, cols - 1).astype(np.int64)
    r0 = np.clip(np.ceil(pix[:, :, 1].min(1) - 0.5), 0, rows).astype(np.int64)
    r1 = np.clip(np.floor(pix[:, :, 1].max(1) - 0.5), -1, rows - 1).astype(np.int64)
    w = np.maximum(c1 - c0 + 1, 0)
    h = np.maximum(r1 - r0 + 1, 0)
    n = w * h
    tri = np.repeat(np.arange(len(pix)), n)
    k = np.arange(tri.size) - np.repeat(np.cumsum(n) - n, n)
    col = c0[tri] + k % np.maximum(w[tri], 1)
    row = r0[tri] + k // np.maximum(w[tri], 1)
    px, py = col + 0.5, row + 0.5
    a, b, c = pix[tri, 0], pix[tri, 1], pix[tri, 2]
    det = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
    l1 = ((b[:, 1] - c[:, 1]) * (px - c[:, 0]) + (c[:, 0] - b[:, 0]) * (py - c[:, 1])) / det
    l2 = ((c[:, 1] - a[:, 1]) * (px - c[:, 0]) + (a[:, 0] - c[:, 0]) * (py - c[:, 1])) / det
    l3 = 1.0 - l1 - l2
    inside = (l1 >= -_EPS) & (l2 >= -_EPS) & (l3 >= -_EPS)
    zt = z[tri]
    height = l1 * zt[:, 0] + l2 * zt[:, 1] + l3 * zt[:, 2]
    return (row * cols + col)[inside], height[inside], ids[tri][inside]


def rasterize_building_ids(triangles: np.ndarray, transform: Affine, shape: Tuple[int, int],
                           triangle_ids: Optional[np.ndarray] = None,
                           fill: Union[float, np.ndarray] = np.nan,
                           progress: Progress = NO_PROGRESS) -> Tuple[np.ndarray, np.ndarray]:
    """DSM (float32, `fill` where no model) and, per cell, the id of the highest triangle
    (NO_BUILDING where none; any id >= 0 is a building, 0 included)."""
    rows, cols = shape
    triangles = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
    ids = np.zeros(len(triangles), np.int64) if triangle_ids is None else np.asarray(triangle_ids, np.int64)
    if ids.shape != (len(triangles),):
        raise RoofReconError(f"{ids.size} triangle ids given for {len(triangles)} triangles")
    if ids.size and ids.min() < 0:
        raise RoofReconError(f"Building ids must be 0 or more, got {int(ids.min())}")
    # Rasterize dense labels 1..K (0 = none) and map them back, so that id 0 is a building like any other.
    building_ids, labels = np.unique(ids, return_inverse=True)
    labels = labels.reshape(-1) + 1
    ok = np.isfinite(triangles).all(axis=(1, 2))
    pix = _to_pixels(triangles[ok], transform)
    z, labels = triangles[ok][:, :, 2], labels[ok]
    e1, e2 = pix[:, 1] - pix[:, 0], pix[:, 2] - pix[:, 0]
    flat = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) > 1e-12  # walls project to a line
    pix, z, labels = pix[flat], z[flat], labels[flat]
    top = np.full(rows * cols, -np.inf)
    top_label = np.zeros(rows * cols, np.int64)
    span = np.maximum(np.ptp(pix[:, :, 0], 1), 0) + 2
    n_cells = (span * (np.maximum(np.ptp(pix[:, :, 1], 1), 0) + 2)).astype(np.int64) if len(pix) else []
    for chunk in _chunks(np.asarray(n_cells, np.int64), MAX_PAIRS_PER_CHUNK):
        cell, height, cid = _cover(pix[chunk], z[chunk], labels[chunk], shape)
        order = np.lexsort((height, cell))            # highest last within each cell
        cell, height, cid = cell[order], height[order], cid[order]
        last = np.flatnonzero(np.r_[cell[1:] != cell[:-1], True]) if cell.size else cell
        cell, height, cid = cell[last], height[last], cid[last]
        higher = height > top[cell]
        top[cell[higher]] = height[higher]
        top_label[cell[higher]] = cid[higher]
        progress.update(chunk.stop / max(len(pix), 1))
    covered = top_label > 0
    dsm = np.broadcast_to(np.asarray(fill, np.float64), shape).ravel().copy()
    dsm[covered] = top[covered]
    top_id = np.full(rows * cols, NO_BUILDING, np.int64)
    top_id[covered] = building_ids[top_label[covered] - 1]
    return dsm.reshape(shape).astype(np.float32), top_id.reshape(shape)


def rasterize_triangles(triangles: np.ndarray, transform: Affine, shape: Tuple[int, int],
                        fill: Union[float, np.ndarray] = np.nan,
                        progress: Progress = NO_PROGRESS) -> Tuple[np.ndarray, np.ndarray]:
    """Triangle soup (T, 3, 3) -> (DSM float32 (rows, cols), building mask bool) on a grid.

    A cell's DSM is the highest triangle over its centre; cells without a model
    get `fill` (a number, or a (rows, cols) array such as the reference DTM).
    """
    dsm, top_id = rasterize_building_ids(triangles, transform, shape, None, fill, progress)
    return dsm, top_id != NO_BUILDING


def rasterize_models(triangles_by_building: Dict[int, np.ndarray], transform: Affine,
                     shape: Tuple[int, int], fill: Union[float, np.ndarray] = np.nan,
                     progress: Progress = NO_PROGRESS) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(DSM, mask, building id raster int32, NO_BUILDING where none) of several buildings' triangle
    soups, keyed by building id (0 or more: `buildmodels` numbers from 0)."""
    parts = [(int(b), np.asarray(t, np.float64).reshape(-1, 3, 3)) for b, t in triangles_by_building.items()]
    if not parts:
        dsm = np.broadcast_to(np.asarray(fill, np.float64), shape).astype(np.float32)
        return dsm, np.zeros(shape, bool), np.full(shape, NO_BUILDING, np.int32)
    tris = np.concatenate([t for _, t in parts])
    ids = np.concatenate([np.full(len(t), b, np.int64) for b, t in parts])
    dsm, top_id = rasterize_building_ids(tris, transform, shape, ids, fill, progress)
    return dsm, top_id != NO_BUILDING, top_id.astype(np.int32)


def triangulate_faces(faces: Sequence[Sequence[np.ndarray]]) -> np.ndarray:
    """Triangles (T, 3, 3) of polygon faces given as [exterior (N, 3), hole, ...] rings (closed or
    open), cut in their plan view by the models' own triangulation: no vertex added, each keeps its
    z, so a non-planar face renders exactly as its triangles. Walls (no plan area) give none."""
    polygons = [[r for r in map(_open_ring, rings) if len(r) >= 3] for rings in faces]
    pts, tris, _ = triangulate_polygons([rings for rings in polygons if rings])
    return pts[tris].reshape(-1, 3, 3)


def _open_ring(ring: np.ndarray) -> np.ndarray:
    ring = np.asarray(ring, np.float64)
    return ring[:-1] if len(ring) > 1 and (ring[0] == ring[-1]).all() else ring   # (a layer's rings repeat their first point)
