"""Alpha-shape outlines: holes kept, right angles where the data has them, curves left curved."""
from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from roofrecon.core.errors import RoofReconError
from roofrecon.core.alpha_shape import alpha_shape, point_spacing_m
from roofrecon.core.models.roof_boundary import dominant_direction_deg, regularize_outline, roof_outline


def _rotated_l_with_courtyard(angle_deg=20.0, seed=0):
    rng = np.random.default_rng(seed)
    g = np.mgrid[0:30:0.5, 0:20:0.5].reshape(2, -1).T + 0.25
    keep = ~((g[:, 0] > 15) & (g[:, 1] > 10)) & ~((g[:, 0] > 4) & (g[:, 0] < 10) & (g[:, 1] > 4) & (g[:, 1] < 9))
    xy = g[keep] + rng.normal(0, 0.1, (int(keep.sum()), 2))
    a = np.radians(angle_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    truth = Polygon([(0, 0), (30, 0), (30, 10), (15, 10), (15, 20), (0, 20)], [[(4, 4), (10, 4), (10, 9), (4, 9)]])
    offset = np.array([651000.0, 6862000.0])  # national-grid offsets must not hurt
    return xy @ rot.T + offset, truth, rot, offset


def test_point_spacing_of_a_grid():
    g = np.mgrid[0:10:0.5, 0:10:0.5].reshape(2, -1).T
    assert point_spacing_m(g) == pytest.approx(0.5)


def test_alpha_shape_keeps_courtyard_and_area():
    xy, truth, rot, offset = _rotated_l_with_courtyard()
    shape = alpha_shape(xy, 1.5)
    assert isinstance(shape, Polygon) and shape.is_valid
    assert len(shape.interiors) == 1
    assert shape.area == pytest.approx(truth.area, rel=0.06)


def test_outline_is_regularised_to_right_angles():
    xy, truth, rot, offset = _rotated_l_with_courtyard(angle_deg=20.0)
    outline = roof_outline(xy)
    assert isinstance(outline, Polygon) and outline.is_valid
    assert len(outline.interiors) == 1
    ring = np.asarray(outline.exterior.coords)
    assert len(ring) - 1 == 6  # the L's six corners, no jogs
    d = np.diff(ring, axis=0)
    angles = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 90
    assert np.all(np.minimum(np.abs(angles - 20), np.abs(angles - 20 + 90) % 90) < 1.0)
    assert dominant_direction_deg(outline) == pytest.approx(20.0, abs=1.0)
    truth_map = Polygon(np.asarray(truth.exterior.coords) @ rot.T + offset,
                        [np.asarray(r.coords) @ rot.T + offset for r in truth.interiors])
    iou = outline.intersection(truth_map).area / outline.union(truth_map).area
    assert iou > 0.93


def test_round_outline_is_not_squared():
    rng = np.random.default_rng(1)
    g = rng.uniform(-6, 6, (1500, 2))
    g = g[np.hypot(g[:, 0], g[:, 1]) < 5]
    outline = roof_outline(g)
    circle = Point(0, 0).buffer(5, 64)
    assert outline.intersection(circle).area / outline.union(circle).area > 0.9
    assert len(outline.exterior.coords) > 10


def test_regularize_leaves_free_form_alone():
    tri = Polygon([(0, 0), (10, 0), (3, 7)])
    out = regularize_outline(tri, 0.3)
    assert out.symmetric_difference(tri).area < 0.05 * tri.area


def test_degenerate_input():
    assert alpha_shape(np.zeros((2, 2)), 1.0).is_empty
    assert alpha_shape(np.column_stack([np.arange(10.0), np.arange(10.0)]), 1.0).is_empty  # collinear
    with pytest.raises(RoofReconError):
        alpha_shape(np.random.default_rng(0).random((10, 2)), 0.0)
    assert roof_outline(np.zeros((0, 2))).is_empty
