"""Rendering triangle soups and polygon faces to a DSM and a mask (core/evaluation/rasterize.py)."""
from __future__ import annotations

import numpy as np
import pytest
from affine import Affine

from roofrecon.core.evaluation import rasterize as rm
from roofrecon.core.errors import RoofReconError
from roofrecon.core.evaluation.metrics import evaluate_reconstruction

CELL = 0.5
GRID = Affine(CELL, 0.0, 100.0, 0.0, -CELL, 220.0)   # 20 x 20 cells over x 100-110, y 210-220
SHAPE = (20, 20)


def box_building(x0, y0, x1, y1, z_eave, z_ridge, ground=0.0):
    """Gable roof (ridge along x at mid y) plus four vertical walls and a floor, as triangles."""
    ym = 0.5 * (y0 + y1)
    a, b, c, d = (x0, y0, z_eave), (x1, y0, z_eave), (x1, y1, z_eave), (x0, y1, z_eave)
    e, f = (x0, ym, z_ridge), (x1, ym, z_ridge)
    roof = [(a, b, f), (a, f, e), (e, f, c), (e, c, d)]
    walls = []
    for p, q in ((a, b), (b, c), (c, d), (d, a)):
        pg, qg = (p[0], p[1], ground), (q[0], q[1], ground)
        walls += [(pg, qg, q), (pg, q, p)]
    floor = [((x0, y0, ground), (x1, y0, ground), (x1, y1, ground)),
             ((x0, y0, ground), (x1, y1, ground), (x0, y1, ground))]
    return np.array(roof + walls + floor, float)


def test_gable_roof_heights_are_interpolated_at_cell_centres():
    tris = box_building(102.0, 212.0, 108.0, 218.0, 3.0, 5.0)
    dsm, mask = rm.rasterize_triangles(tris, GRID, SHAPE, fill=-1.0)
    # x 102-108 -> cols 4-15, y 212-218 -> rows 4-15: 12 x 12 cells.
    assert mask.sum() == 144 and mask[4:16, 4:16].all()
    assert dsm[~mask].tolist() == [-1.0] * (400 - 144)
    # Cell centre y = 220 - (row + 0.5) * 0.5; height = 3 + 2 * (1 - |y - 215| / 3).
    rows = np.arange(4, 16)
    y = 220.0 - (rows + 0.5) * CELL
    expected = 3.0 + 2.0 * (1.0 - np.abs(y - 215.0) / 3.0)
    assert dsm[4:16, 7] == pytest.approx(expected, abs=1e-5)
    assert dsm.dtype == np.float32


def test_highest_surface_wins_and_fill_array_is_kept():
    low = box_building(101.0, 211.0, 109.0, 219.0, 2.0, 2.0)
    high = box_building(104.0, 214.0, 106.0, 216.0, 7.0, 7.0)
    dtm = np.full(SHAPE, 0.25)
    dsm, mask = rm.rasterize_triangles(np.concatenate([high, low]), GRID, SHAPE, fill=dtm)
    assert dsm[10, 10] == pytest.approx(7.0)      # inside the tall one
    assert dsm[3, 3] == pytest.approx(2.0)        # only the low one
    assert dsm[0, 0] == pytest.approx(0.25)       # no model: the DTM
    assert mask.sum() == 16 * 16


@pytest.mark.parametrize("first, second", [(0, 1), (7, 9), (0, 1_000_003)])
def test_models_get_their_building_ids_and_chunks_change_nothing(monkeypatch, first, second):
    # Ids from 0 (as 'Build building models' numbers them) and sparse ids are buildings like any other.
    models = {first: box_building(101.0, 211.0, 104.0, 219.0, 3.0, 6.0),
              second: box_building(105.0, 211.0, 109.0, 215.0, 4.0, 4.0)}
    dsm, mask, ids = rm.rasterize_models(models, GRID, SHAPE)
    assert set(np.unique(ids)) == {rm.NO_BUILDING, first, second}
    assert ((ids != rm.NO_BUILDING) == mask).all() and np.isnan(dsm[~mask]).all()
    assert (ids == first).sum() == 6 * 16 and (ids == second).sum() == 8 * 8
    monkeypatch.setattr(rm, "MAX_PAIRS_PER_CHUNK", 50)
    dsm2, _, ids2 = rm.rasterize_models(models, GRID, SHAPE)
    assert np.array_equal(ids, ids2) and np.allclose(dsm, dsm2, equal_nan=True)


def test_models_off_the_grid_or_empty_give_only_fill():
    far = box_building(500.0, 500.0, 510.0, 510.0, 3.0, 3.0)
    dsm, mask = rm.rasterize_triangles(far, GRID, SHAPE, fill=1.5)
    assert not mask.any() and (dsm == 1.5).all()
    dsm, mask, ids = rm.rasterize_models({}, GRID, SHAPE, fill=0.0)
    assert not mask.any() and (ids == rm.NO_BUILDING).all()
    with pytest.raises(RoofReconError):
        rm.rasterize_building_ids(far, GRID, SHAPE, triangle_ids=np.array([1, 2]))


def test_concave_face_and_face_with_a_hole_cover_exactly_their_area():
    ell = np.array([[100, 210, 3], [110, 210, 3], [110, 215, 3], [105, 215, 3], [105, 220, 3],
                    [100, 220, 3]], float)
    tris = rm.triangulate_faces([[ell]])
    assert tris.shape == (4, 3, 3)
    _, mask = rm.rasterize_triangles(tris, GRID, SHAPE)
    assert mask.sum() == 400 - 100                  # the 5 m x 5 m notch stays empty
    outer = np.array([[101, 211, 4], [109, 211, 4], [109, 219, 4], [101, 219, 4]], float)
    hole = np.array([[104, 214, 4], [106, 214, 4], [106, 216, 4], [104, 216, 4]], float)
    tris = rm.triangulate_faces([[outer, hole]])
    dsm, mask = rm.rasterize_triangles(tris, GRID, SHAPE)
    assert mask.sum() == 16 * 16 - 4 * 4
    assert not mask[8:12, 8:12].any()
    assert np.allclose(dsm[mask], 4.0)


def test_faces_read_back_from_a_layer_render_as_the_models_triangulate_them():
    # Closed rings as a layer gives them back; holes touching each other and the outline; a tilted
    # face; a wall (no plan area). The triangles are the models' own (no vertex added, z kept).
    from shapely.geometry import Point, Polygon

    outer = [(101, 211), (109, 211), (109, 215), (109, 219), (101, 219)]
    holes = [[(103, 213), (103, 215), (105, 215), (105, 213)], [(105, 215), (105, 217), (107, 217), (107, 215)],
             [(109, 215), (108, 216), (108, 214)]]

    def tilted(ring):      # z = 2 + 0.5 x', closed like shapely's coords
        ring = np.array(ring + ring[:1], float)
        return np.column_stack([ring, 2.0 + 0.5 * (ring[:, 0] - 100.0)])

    wall = np.array([[101, 211, 0], [109, 211, 0], [109, 211, 6], [101, 211, 6], [101, 211, 0]], float)
    tris = rm.triangulate_faces([[tilted(outer)] + [tilted(h) for h in holes], [wall]])
    xy = tris[:, :, :2]
    area = 0.5 * np.abs(np.cross(xy[:, 1] - xy[:, 0], xy[:, 2] - xy[:, 0])).sum()
    assert area == pytest.approx(Polygon(outer, holes).area)
    assert set(map(tuple, tris.reshape(-1, 3)[:, :2].tolist())) <= set(outer) | {p for h in holes for p in h}
    assert np.allclose(tris[:, :, 2], 2.0 + 0.5 * (tris[:, :, 0] - 100.0))
    dsm, mask = rm.rasterize_triangles(tris, GRID, SHAPE)
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]]
    cx, cy = 100.0 + (cols + 0.5) * CELL, 220.0 - (rows + 0.5) * CELL
    face = Polygon(outer, holes)
    centres = [Point(x, y) for x, y in zip(cx.ravel(), cy.ravel())]
    clear = np.array([face.boundary.distance(c) > 1e-9 for c in centres]).reshape(SHAPE)  # (on an edge: either)
    assert np.array_equal(mask[clear], np.array([face.contains(c) for c in centres]).reshape(SHAPE)[clear])
    assert np.allclose(dsm[mask], 2.0 + 0.5 * (cx[mask] - 100.0), atol=1e-5)


@pytest.mark.parametrize("first, second", [(0, 1), (1, 2), (0, 40)])
def test_rendered_truth_scores_one_against_itself(first, second):
    models = {first: box_building(101.0, 211.0, 104.0, 219.0, 3.0, 6.0),
              second: box_building(105.0, 211.0, 109.0, 215.0, 4.0, 4.0)}
    dtm = np.zeros(SHAPE)
    dsm, mask, ids = rm.rasterize_models(models, GRID, SHAPE, fill=dtm)
    s = evaluate_reconstruction(dsm, dtm, mask, dsm, mask, CELL, ref_ids=ids, test_ids=ids)
    assert (s.iou_2d, s.iou_3d, s.n_matched) == (1.0, 1.0, 2)
