"""Triangulating plan polygons: every ring edge kept, area preserved, no slivers on collinear runs."""
from __future__ import annotations

import numpy as np
import pytest

from roofrecon.core.models.triangulation import points_in_rings, signed_area, triangulate_polygon, triangulate_polygons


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


def test_collinear_runs_make_no_slivers():
    ring = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [3, 1], [2, 1], [1, 1], [0, 1]], float)
    _, tris = triangulate_polygon(ring, conforming=False)
    assert len(tris) == len(ring) - 2
    assert np.all(_areas(ring, tris) > 0.1)


def _smallest_angle_deg(pts, tris):
    a, b, c = (pts[tris[:, k], :2] for k in range(3))
    angles = [np.arccos(np.clip(np.einsum("ij,ij->i", q - p, r - p) /
                                (np.linalg.norm(q - p, axis=1) * np.linalg.norm(r - p, axis=1)), -1, 1))
              for p, q, r in ((a, b, c), (b, c, a), (c, a, b))]
    return float(np.degrees(np.min(angles)))


def test_faces_split_for_their_neighbours_get_the_delaunay_triangles_not_earcut_fans():
    from scipy.spatial import Delaunay

    # A convex face (its Delaunay triangles are the best there are) whose long sides are split at
    # different places: earcut alone fans them from one corner, smallest angle 1 degree.
    bottom = np.column_stack([np.linspace(0, 12, 13), np.zeros(13)])
    top = np.column_stack([np.linspace(12, 0, 5), np.full(5, 2.0)])
    ring = np.vstack([bottom, [[12, 1]], top, [[0, 1]]]) + [651000.0, 6862000.0]
    pts, tris = triangulate_polygon(ring, conforming=False)
    best = _smallest_angle_deg(ring, Delaunay(ring - ring.mean(axis=0)).simplices)
    assert best > 18.0
    assert _smallest_angle_deg(pts, tris) == pytest.approx(best)
    assert _areas(pts, tris).sum() == pytest.approx(abs(signed_area(ring)))


def test_holes_triangulated_even_when_touching_the_exterior():
    ext = np.array([[0, 0], [10, 0], [10, 6], [10, 10], [0, 10]], float)
    inner = np.array([[3, 3], [3, 5], [5, 5], [5, 3]], float)
    touching = np.array([[10, 6], [8, 7], [8, 5]], float)       # shares the exterior vertex (10, 6)
    rings = [ext, inner, touching]
    pts, tris = triangulate_polygon(ext, [inner, touching], conforming=False)
    expected = 100.0 - 4.0 - 2.0
    assert _areas(pts, tris).sum() == pytest.approx(expected)
    assert np.all(_areas(pts, tris) > 0)
    assert points_in_rings(pts[tris].mean(axis=1), rings).all()


def _square(x0, y0, x1, y1):
    return np.array([(x0, y1), (x1, y1), (x1, y0), (x0, y0)], float)     # clockwise, as a hole


def _lattice_holes(rng, each=lambda ring: ring):
    """2-4 rectangular holes on a 1 m lattice of a 10 m square, touching at corners but not overlapping,
    each passed through `each` as it is drawn."""
    holes, taken = [], set()
    for _ in range(rng.integers(2, 5)):
        x, y, w, h = rng.integers(1, 8), rng.integers(1, 8), rng.integers(1, 3), rng.integers(1, 3)
        cells = {(i, j) for i in range(x, x + w) for j in range(y, y + h)}
        if not cells & taken and x + w <= 9 and y + h <= 9:
            taken |= cells
            holes.append(each(_square(x, y, x + w, y + h)))
    return holes


def test_holes_touching_each_other_and_the_outline_triangulate_into_a_closed_surface():
    from collections import Counter

    from shapely.geometry import Polygon

    # Roof faces around several neighbours: holes on a 1 m lattice touch at corners, share bridge
    # ends and lie in line with each other's edges (a face of a synthetic scene, raw points, seed 1).
    # Before: about one in 17 such configurations failed or gave a surface with an edge used twice.
    rng = np.random.default_rng(0)
    tested = 0
    for _ in range(600):
        holes = _lattice_holes(rng)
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


def _split_edges(ring, pieces):
    """The ring with each edge cut into `pieces` collinear parts (edges split for neighbouring faces)."""
    t = np.arange(pieces)[:, None] / pieces
    return np.concatenate([a + t * (b - a) for a, b in zip(ring, np.roll(ring, -1, axis=0))])


def test_several_holes_with_collinear_vertices_touching_each_other_and_the_outline_keep_every_ring_edge():
    from shapely.geometry import Polygon

    # Earcut alone drops vertices in line with their neighbours (about one such polygon in three here)
    # and runs diagonals through vertices where rings touch: T-junctions with the neighbouring faces.
    rng = np.random.default_rng(1)
    tested, polygons, one_by_one = 0, [], []
    for _ in range(400):
        holes = _lattice_holes(rng, lambda ring: _split_edges(ring, rng.integers(1, 4)))
        ext = np.array([(0, 0), (10, 0), (10, 4), (rng.integers(6, 9), 5), (10, 6), (10, 10), (0, 10)], float)
        ext = _split_edges(ext, rng.integers(1, 4))
        polygon = Polygon(ext, holes)
        if len(holes) < 2 or not polygon.is_valid:
            continue
        tested += 1
        offset = np.array([651000.0, 6862000.0])
        pts, tris = triangulate_polygon(ext + offset, [h + offset for h in holes], conforming=False)
        polygons.append([ext + offset] + [h + offset for h in holes])
        one_by_one.append(tris + sum(len(r) for rings in polygons[:-1] for r in rings))
        assert len(pts) == len(ext) + sum(map(len, holes))             # no vertex added
        assert _areas(pts, tris).sum() == pytest.approx(polygon.area)
        assert np.all(_areas(pts, tris) > 0)
        # welded by position: every ring vertex a corner, every ring edge made of triangle edges
        # (one edge or, where another ring's vertex lies on it, several), none through a vertex
        _, at = np.unique(pts, axis=0, return_inverse=True)
        at = at.reshape(-1)
        assert set(at[tris].ravel()) == set(at)
        a, b = pts[tris.ravel()], pts[tris[:, [1, 2, 0]].ravel()]
        rel = pts[:, None, :] - a[None]
        d = b - a
        along = np.einsum("nej,ej->ne", rel, d) / np.einsum("ij,ij->i", d, d)
        off = np.abs(d[:, 0] * rel[..., 1] - d[:, 1] * rel[..., 0]) / np.linalg.norm(d, axis=1)
        assert not np.any((along > 1e-9) & (along < 1 - 1e-9) & (off < 1e-9))
        t = at[tris]
        tri_edges = {tuple(sorted(e)) for e in np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]).tolist()}
        start = 0
        for ring in [ext] + holes:
            i = start + np.arange(len(ring))
            start += len(ring)
            for p, q in zip(i, np.roll(i, -1)):
                on = np.flatnonzero(_on_segment(pts, pts[p], pts[q]))
                chain = at[on[np.argsort(np.linalg.norm(pts[on] - pts[p], axis=1))]]
                chain = chain[np.r_[True, chain[1:] != chain[:-1]]]        # (copies of a point: one)
                assert all(tuple(sorted(e)) in tri_edges for e in zip(chain[:-1], chain[1:]))
    assert tested > 150
    # all at once (flipped in the same rounds): the same triangles
    _, tris, counts = triangulate_polygons(polygons)
    assert counts.tolist() == [len(t) for t in one_by_one]
    assert np.array_equal(np.sort(tris, axis=1), np.sort(np.concatenate(one_by_one), axis=1))


def _on_segment(pts, p, q):
    """Points on the closed segment p-q."""
    d, w = q - p, pts - p
    along = w @ d / (d @ d)
    return (np.abs(d[0] * w[:, 1] - d[1] * w[:, 0]) <= 1e-9 * np.linalg.norm(d)) & (along >= -1e-12) & (along <= 1 + 1e-12)
