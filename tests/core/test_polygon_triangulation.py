"""Triangulating plan polygons: every ring edge kept, area preserved, no slivers on collinear runs."""
from __future__ import annotations

import numpy as np
import pytest

from roofrecon.core.models.triangulation import ear_clip, points_in_rings, signed_area, triangulate_polygon


def _areas(pts, tris):
    a, b, c = (pts[tris[:, k], :2] for k in range(3))
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def _edges(tris):
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    return {tuple(sorted(x)) for x in e.tolist()}


COMB = np.array([[0, 0], [10, 0], [10, 10], [8, 10], [8, 2], [6, 2], [6, 10], [4, 10], [4, 2], [2, 2],
                 [2, 10], [0, 10]], float) + [651000.0, 6862000.0]


def test_concave_polygon_keeps_its_edges_without_extra_points():
    pts, tris = triangulate_polygon(COMB, conforming=False)
    assert len(pts) == len(COMB)
    assert np.all(_areas(pts, tris) > 0)
    assert _areas(pts, tris).sum() == pytest.approx(abs(signed_area(COMB)))
    ring = {tuple(sorted((i, (i + 1) % len(COMB)))) for i in range(len(COMB))}
    assert ring <= _edges(tris)


def test_hole_and_interior_points():
    ext = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    hole = np.array([[3, 3], [3, 5], [5, 5], [5, 3]], float)
    g = np.mgrid[0.5:10:1.0, 0.5:10:1.0].reshape(2, -1).T
    g = g[points_in_rings(g, [ext, hole])]
    pts, tris = triangulate_polygon(ext, [hole], interior_points=g, conforming=False)
    assert _areas(pts, tris).sum() == pytest.approx(96.0)
    centroids = pts[tris].mean(axis=1)
    assert points_in_rings(centroids, [ext, hole]).all()


def test_ear_clipping_of_collinear_runs_makes_no_slivers():
    ring = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [3, 1], [2, 1], [1, 1], [0, 1]], float)
    tris = ear_clip(ring)
    assert len(tris) == len(ring) - 2
    assert np.all(_areas(ring, tris) > 0.1)


def test_holes_bridged_for_ear_clipping_even_when_touching_the_exterior():
    from roofrecon.core.models.triangulation import _boundary_loops

    ext = np.array([[0, 0], [10, 0], [10, 6], [10, 10], [0, 10]], float)
    inner = np.array([[3, 3], [3, 5], [5, 5], [5, 3]], float)
    touching = np.array([[10, 6], [8, 7], [8, 5]], float)       # shares the exterior vertex (10, 6)
    rings = [ext, inner, touching]
    pts = np.concatenate(rings)
    tris = np.concatenate([lp[ear_clip(pts[lp])] for lp in _boundary_loops(rings)])
    expected = 100.0 - 4.0 - 2.0
    assert _areas(pts, tris).sum() == pytest.approx(expected)
    assert np.all(_areas(pts, tris) > 0)
    assert points_in_rings(pts[tris].mean(axis=1), rings).all()


def _square(x0, y0, x1, y1):
    return np.array([(x0, y1), (x1, y1), (x1, y0), (x0, y0)], float)     # clockwise, as a hole


def test_holes_touching_each_other_and_the_outline_triangulate_into_a_closed_surface():
    from collections import Counter

    from shapely.geometry import Polygon

    # Roof faces around several neighbours: holes on a 1 m lattice touch at corners, share bridge
    # ends and lie in line with each other's edges (a face of a synthetic scene, raw points, seed 1).
    # Before: about one in 17 such configurations failed or gave a surface with an edge used twice.
    rng = np.random.default_rng(0)
    tested = 0
    for _ in range(600):
        holes, taken = [], set()
        for _ in range(rng.integers(2, 5)):
            x, y, w, h = rng.integers(1, 8), rng.integers(1, 8), rng.integers(1, 3), rng.integers(1, 3)
            cells = {(i, j) for i in range(x, x + w) for j in range(y, y + h)}
            if not cells & taken and x + w <= 9 and y + h <= 9:
                taken |= cells
                holes.append(_square(x, y, x + w, y + h))
        ext = np.array([(0, 0), (10, 0), (10, 4), (rng.integers(6, 9), 5), (10, 6), (10, 10), (0, 10)], float)
        if not holes or not Polygon(ext, holes).is_valid:
            continue
        tested += 1
        pts, tris = triangulate_polygon(ext, holes, conforming=False)
        assert _areas(pts, tris).sum() == pytest.approx(Polygon(ext, holes).area)
        assert np.all(_areas(pts, tris) > -1e-12)
        # corners welded by position: every edge used at most once each way (a closed surface)
        _, at = np.unique(pts[:, :2], axis=0, return_inverse=True)
        t = at.reshape(-1)[tris]
        directed = Counter(map(tuple, np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]).tolist()))
        assert max(directed.values()) == 1
    assert tested > 300
