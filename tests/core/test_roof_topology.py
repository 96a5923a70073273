"""Roof topology: faces tile the footprint, ridges follow plane intersections, steps stay steps."""
from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import box
from shapely.ops import unary_union

from roofrecon.core.models.triangulation import points_in_rings
from roofrecon.core.models.roof_boundary import roof_outline
from roofrecon.core.models.roof_topology import (_Grid, intersection_line, nearest_inlier_labels, plane_height_coefficients,
                                          roof_topology)


def _topology(model_roofs, faces, noise_m=0.05, seed=0, footprint=None):
    xyz, label = model_roofs.sample_points(faces, noise_m=noise_m, seed=seed)
    prims = [p for p, _ in faces]
    fp = footprint if footprint is not None else roof_outline(xyz[:, :2])
    return roof_topology(xyz[:, :2], label, prims, fp), fp, prims


def _assert_tiles(topo, fp):
    polys = [p for _, p in topo.faces]
    assert all(p.is_valid for p in polys)
    union = unary_union(polys)
    assert sum(p.area for p in polys) == pytest.approx(union.area, rel=1e-9)  # no overlaps
    assert union.symmetric_difference(fp).area < 1e-6 * fp.area            # no gaps


def _shared_vertices(pa, pb):
    a = {tuple(np.round(c, 9)) for c in pa.exterior.coords}
    return np.array([c for c in pb.exterior.coords if tuple(np.round(c, 9)) in a])


@pytest.mark.parametrize("noise_m", [0.05, 0.3])
def test_gable_ridge_on_intersection_line(model_roofs, noise_m):
    topo, fp, prims = _topology(model_roofs, model_roofs.gable(), noise_m=noise_m)
    _assert_tiles(topo, fp)
    assert len(topo.faces) == 2
    shared = _shared_vertices(topo.faces[0][1], topo.faces[1][1])
    assert len(shared) >= 2
    np.testing.assert_allclose(shared[:, 1], 4.0, atol=1e-6)   # the ridge y = 4
    assert [e.kind for e in topo.edges] == ["ridge"]


def test_hip_faces_meet_where_planes_have_equal_height(model_roofs):
    topo, fp, prims = _topology(model_roofs, model_roofs.hip(), noise_m=0.1)
    _assert_tiles(topo, fp)
    assert sorted(k for k, _ in topo.faces) == [0, 1, 2, 3]
    for i, (ka, pa) in enumerate(topo.faces):
        for kb, pb in topo.faces[i + 1:]:
            shared = _shared_vertices(pa, pb)
            if len(shared):
                za = prims[ka].height_at(shared[:, :2])
                zb = prims[kb].height_at(shared[:, :2])
                np.testing.assert_allclose(za, zb, atol=1e-6)
    assert {e.kind for e in topo.edges} == {"ridge"}
    assert len(topo.edges) == 5  # 4 hips + the ridge


def test_step_between_flat_roofs_stays_a_step(model_roofs):
    topo, fp, prims = _topology(model_roofs, model_roofs.stepped_flat())
    _assert_tiles(topo, fp)
    assert [e.kind for e in topo.edges] == ["step"]
    low = [p for k, p in topo.faces if k == 0][0]
    assert low.bounds[2] == pytest.approx(10.0, abs=0.5)


def test_given_footprint_is_tiled_exactly(model_roofs):
    fp = box(-0.5, -0.5, 12.5, 8.5)
    topo, _, _ = _topology(model_roofs, model_roofs.gable(), footprint=fp)
    _assert_tiles(topo, fp)


def test_parallel_planes_have_no_intersection_line(model_roofs):
    a = model_roofs.plane(0, 0, 10.0, 0.0, 0.3)
    b = model_roofs.plane(1, 0, 12.0, 0.0, 0.3)
    origin = np.zeros(2)
    assert intersection_line(plane_height_coefficients(a, origin), plane_height_coefficients(b, origin)) is None
    n, c = intersection_line(plane_height_coefficients(a, origin),
                             plane_height_coefficients(model_roofs.plane(2, 0, 13.0, 0.0, -0.3), origin))
    assert abs(n[1]) == pytest.approx(1.0) and c / n[1] == pytest.approx(5.0)


def test_sliver_primitive_is_absorbed(model_roofs):
    faces = model_roofs.gable()
    sliver = (model_roofs.plane(9, 0, 30.0, 0.0, 0.0), box(5.0, 3.9, 5.3, 4.1))
    xyz, label = model_roofs.sample_points(faces, seed=3)
    sx = np.array([[5.1, 4.0, 30.0]])
    xyz = np.vstack([xyz, sx])
    label = np.concatenate([label, [2]])
    fp = roof_outline(xyz[:, :2])
    topo = roof_topology(xyz[:, :2], label, [faces[0][0], faces[1][0], sliver[0]], fp)
    _assert_tiles(topo, fp)
    assert sorted(k for k, _ in topo.faces) == [0, 1]


def test_points_move_to_the_primitive_that_fits_them(model_roofs):
    from roofrecon.core.models.roof_topology import best_fitting_labels

    low = model_roofs.plane(0, 0, 10.0, 0.0, 0.0)
    high = model_roofs.plane(1, 0, 11.0, 0.0, 0.0)
    g = np.mgrid[0:10:0.5, 0:10:0.5].reshape(2, -1).T
    on_high = (g[:, 0] > 6) & (g[:, 1] > 6)
    z = np.where(on_high, 11.0, 10.0)
    label = np.where(on_high & (g[:, 0] > 7.5), 1, 0)       # the low plane's band took part of the high roof
    fixed = best_fitting_labels(np.column_stack([g, z]), label, [low, high])
    assert np.array_equal(fixed[~on_high], label[~on_high])
    assert np.mean(fixed[on_high] == 1) > np.mean(label[on_high] == 1)


def _inlier_scene(kind):
    """Inliers of four faces (quadrants): a lattice (many equidistant inliers) with stray inliers of
    other faces, or sparse random points (cells much finer than the points); some duplicated with
    another label."""
    rng = np.random.default_rng(3)
    if kind == "lattice":
        gx, gy = np.meshgrid(np.arange(0.0, 20.0, 0.4), np.arange(0.0, 12.0, 0.4))
        xy = np.column_stack([gx.ravel(), gy.ravel()])
    else:
        xy = rng.random((300, 2)) * [20.0, 12.0]
    label = (xy[:, 0] > 8.0).astype(np.int64) + 2 * (xy[:, 1] > 6.0)
    stray = rng.random(len(xy)) < (0.03 if kind == "lattice" else 0.0)
    label[stray] = rng.integers(0, 4, stray.sum())
    return np.vstack([xy, xy[:20]]), np.concatenate([label, (label[:20] + 1) % 4])


@pytest.mark.parametrize("kind", ["lattice", "sparse"])
@pytest.mark.parametrize("block_cells", [2, 4, 7])
def test_block_labels_are_those_of_one_query_per_cell(kind, block_cells):
    from scipy.spatial import cKDTree

    xy, label = _inlier_scene(kind)
    grid = _Grid((-1.0, -1.0, 21.0, 13.0), 0.2)
    cx, cy = grid.centers()
    expected = label[cKDTree(xy).query(np.column_stack([cx.ravel(), cy.ravel()]), k=1)[1]]
    got = nearest_inlier_labels(grid, xy, label, block_cells=block_cells)
    np.testing.assert_array_equal(got, expected.reshape(grid.rows, grid.cols))


def test_faces_follow_the_roof_seen_from_above_where_lidar_sees_under_an_eave(model_roofs):
    # the upper roof overhangs the lower one by 0.6 m, and lidar saw the lower roof under the eave
    faces = model_roofs.stepped_flat()
    xyz, label = model_roofs.sample_points(faces, noise_m=0.02, seed=5)
    under = np.random.default_rng(6).uniform([10.0, 0.0], [10.6, 10.0], (40, 2))
    xyz = np.vstack([xyz, np.column_stack([under, np.full(len(under), 15.0)])])
    label = np.concatenate([label, np.zeros(len(under), label.dtype)])
    prims = [p for p, _ in faces]
    fp = box(0.0, 0.0, 16.0, 10.0)
    topo = roof_topology(xyz[:, :2], label, prims, fp, z=xyz[:, 2])
    _assert_tiles(topo, fp)
    high = unary_union([p for k, p in topo.faces if k == 1])
    low = unary_union([p for k, p in topo.faces if k == 0])
    assert high.area == pytest.approx(60.0, abs=3.0)                # the eave covers the overhang
    upper = points_in_rings(xyz[label == 1, :2], [np.asarray(g.exterior.coords)[:-1]
                                                  for g in getattr(low, "geoms", [low])])
    assert not upper.any()                                          # no point of the upper roof in the lower face


def test_ridge_that_turns_into_a_step_is_followed_not_cut_across(model_roofs):
    # a gable whose north plane runs on past the ridge line at one end (a higher wing): the two
    # planes meet on their intersection line for x < 8 and at a step beyond it
    (a, pa), (b, pb) = model_roofs.gable()
    pa = pa.difference(box(8.0, 2.0, 12.0, 4.0))
    pb = pb.union(box(8.0, 2.0, 12.0, 4.0))
    faces = [(a, pa), (b, pb)]
    xyz, label = model_roofs.sample_points(faces, noise_m=0.02, seed=3)
    fp = box(0.0, 0.0, 12.0, 8.0)
    topo = roof_topology(xyz[:, :2], label, [a, b], fp, z=xyz[:, 2])
    _assert_tiles(topo, fp)
    south = unary_union([p for k, p in topo.faces if k == 0])
    assert south.area == pytest.approx(pa.area, abs=1.5)
    inside = points_in_rings(xyz[label == 1, :2], [np.asarray(g.exterior.coords)[:-1]
                                                   for g in getattr(south, "geoms", [south])])
    assert inside.sum() <= 2                     # the wing's points stay out of the south face
    assert {e.kind for e in topo.edges} == {"ridge"}
