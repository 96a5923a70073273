"""Metrics of core/evaluation/metrics.py on hand-made rasters; every expected value is worked out here."""
from __future__ import annotations

import json

import numpy as np
import pytest

from roofrecon.core.errors import RoofReconError
from roofrecon.core.evaluation.metrics import (
    evaluate_reconstruction,
    building_shape_accuracy,
    group_percentile,
    roof_shape_accuracy,
)
from roofrecon.core.evaluation.alignment import align_test_to_reference, shift_grid

CELL = 0.5
AREA = CELL * CELL


def scene(rows=10, cols=10, box=(3, 7, 3, 7), height=6.0, ground=10.0):
    """Flat ground at `ground` m, one flat-roofed 4x4-cell building `height` m tall."""
    dtm = np.full((rows, cols), ground)
    mask = np.zeros((rows, cols), bool)
    r0, r1, c0, c1 = box
    mask[r0:r1, c0:c1] = True
    dsm = np.where(mask, ground + height, ground)
    return dsm, dtm, mask


def test_truth_against_itself_scores_one_everywhere():
    dsm, dtm, mask = scene()
    s = evaluate_reconstruction(dsm, dtm, mask, dsm, mask, CELL)
    for v in (s.comp_2d, s.corr_2d, s.iou_2d, s.comp_3d, s.corr_3d, s.iou_3d):
        assert v == pytest.approx(1.0)
    assert s.height_error_68_m == 0.0
    assert (s.n_ref_buildings, s.n_test_buildings, s.n_matched) == (1, 1, 1)
    assert s.per_building[0]["iou_2d"] == pytest.approx(1.0)
    assert s.per_building[0]["iou_3d"] == pytest.approx(1.0)


def test_building_shifted_by_one_pixel():
    dsm, dtm, mask = scene()
    tdsm, _, tmask = scene(box=(3, 7, 4, 8))   # one column east
    s = evaluate_reconstruction(dsm, dtm, mask, tdsm, tmask, CELL)
    # 16 reference cells, 16 test cells, 12 shared: TP 12, FN 4, FP 4.
    assert s.comp_2d == pytest.approx(12 / 16)
    assert s.corr_2d == pytest.approx(12 / 16)
    assert s.iou_2d == pytest.approx(12 / 20)
    # Same in 3D with 6 m columns: TP 12*6, FN 4*6, FP 4*6 (times the cell area).
    assert s.iou_3d == pytest.approx(12 / 20)
    assert s.counts["tp_3d_m3"] == pytest.approx(12 * 6 * AREA)
    assert s.counts["fp_2d_m2"] == pytest.approx(4 * AREA)
    # |dDSM| over the 20 building cells: 12 zeros (sorted positions 0-11) and 8 sixes (12-19);
    # the 68th percentile sits at position 0.68 * 19 = 12.92, among the sixes.
    assert s.height_error_68_m == pytest.approx(6.0)
    # Roof also 1 m too high: 12 ones, 4 sixes (missed), 4 sevens (extra): position 12.92 -> 6.
    s = evaluate_reconstruction(dsm, dtm, mask, np.where(tmask, tdsm + 1.0, tdsm), tmask, CELL)
    assert s.height_error_68_m == pytest.approx(6.0)
    assert s.corr_3d == pytest.approx(12 * 6 / (16 * 7))
    assert s.n_matched == 1 and s.per_building[0]["iou_2d"] == pytest.approx(0.6)


def test_roof_too_high():
    dsm, dtm, mask = scene()
    s = evaluate_reconstruction(dsm, dtm, mask, dsm + np.where(mask, 2.0, 0.0), mask, CELL)
    # 2D perfect; per cell h_ref 6, h_test 8: TP 6, FN 0, FP 2.
    assert s.iou_2d == pytest.approx(1.0)
    assert s.comp_3d == pytest.approx(1.0)
    assert s.corr_3d == pytest.approx(6 / 8)
    assert s.iou_3d == pytest.approx(6 / 8)
    assert s.height_error_68_m == pytest.approx(2.0)


def test_roof_below_the_ground():
    dsm, dtm, mask = scene()
    test = np.where(mask, 10.0 - 1.0, 10.0)    # the model's roof sits 1 m under the DTM
    s = evaluate_reconstruction(dsm, dtm, mask, test, mask, CELL)
    # h_test = -1: TP min(6, 0) = 0, FN 6, FP 0 + |-1| = 1 per cell.
    assert s.comp_3d == 0.0 and s.corr_3d == 0.0 and s.iou_3d == 0.0
    assert s.counts["fn_3d_m3"] == pytest.approx(16 * 6 * AREA)
    assert s.counts["fp_3d_m3"] == pytest.approx(16 * 1 * AREA)
    assert s.iou_2d == pytest.approx(1.0)


def test_half_height_roof_and_extra_building():
    dsm, dtm, mask = scene(rows=10, cols=14)
    test = np.where(mask, 13.0, 10.0)           # 3 m instead of 6 m
    tmask = mask.copy()
    tmask[0:2, 11:13] = True                      # an invented 2x2 building, 4 m tall
    test[0:2, 11:13] = 14.0
    s = evaluate_reconstruction(dsm, dtm, mask, test, tmask, CELL)
    tp, fn, fp = 16 * 3, 16 * 3, 4 * 4
    assert s.comp_3d == pytest.approx(tp / (tp + fn))
    assert s.corr_3d == pytest.approx(tp / (tp + fp))
    assert s.iou_3d == pytest.approx(tp / (tp + fn + fp))
    assert (s.n_ref_buildings, s.n_test_buildings, s.n_matched) == (1, 2, 1)
    extra = [b for b in s.per_building if b["ref_building"] == -1]
    assert len(extra) == 1 and extra[0]["area_test_m2"] == pytest.approx(4 * AREA)
    assert extra[0]["fp_area_m2"] == pytest.approx(4 * AREA) and extra[0]["corr_2d"] == 0.0
    assert s.per_building[0]["fn_area_m2"] == 0.0
    # Building 1 alone: the invented building is not in its region, so only the missing half counts.
    assert s.per_building[0]["comp_3d"] == pytest.approx(0.5)
    assert s.per_building[0]["corr_3d"] == pytest.approx(1.0)


def test_nodata_cells_are_left_out_of_the_reference_and_missing_in_the_test():
    dsm, dtm, mask = scene()
    ref = dsm.copy()
    ref[3, 3:7] = np.nan                          # a reference void over one roof row
    test = dsm.copy()
    test[6, 3:7] = np.nan                         # a test void over another row
    s = evaluate_reconstruction(ref, dtm, mask, test, mask, CELL)
    # Reference void: 4 cells out. Test void: 4 reference cells missed. TP 8, FN 4, FP 0.
    assert s.comp_2d == pytest.approx(8 / 12)
    assert s.corr_2d == pytest.approx(1.0)
    assert s.iou_3d == pytest.approx(8 / 12)
    # |dDSM| exists on the 8 shared cells only, all 0.
    assert s.height_error_68_m == 0.0
    # A ref_valid mask acts like NaN.
    valid = np.ones(mask.shape, bool)
    valid[3, 3:7] = False
    s2 = evaluate_reconstruction(dsm, dtm, mask, test, mask, CELL, ref_valid=valid)
    assert s2.iou_2d == pytest.approx(s.iou_2d)


def test_per_building_matching_at_iou_half():
    dsm, dtm, mask = scene(rows=10, cols=20)
    mask[3:7, 12:16] = True                       # a second reference building
    dsm = np.where(mask, 16.0, 10.0)
    tmask = np.zeros_like(mask)
    tmask[3:7, 3:7] = True                        # building 1 exactly
    tmask[3:5, 12:16] = True                      # half of building 2: IoU 8/16 = 0.5, matches
    s = evaluate_reconstruction(dsm, dtm, mask, np.where(tmask, 16.0, 10.0), tmask, CELL)
    assert s.n_matched == 2
    ious = sorted(b["iou_2d"] for b in s.per_building)
    assert ious == pytest.approx([0.5, 1.0])
    assert sorted(b["fn_area_m2"] for b in s.per_building) == pytest.approx([0.0, 8 * AREA])
    tmask[4, 12:16] = False                       # a quarter: IoU 4/16, no match
    s = evaluate_reconstruction(dsm, dtm, mask, np.where(tmask, 16.0, 10.0), tmask, CELL)
    assert s.n_matched == 1
    unmatched = [b for b in s.per_building if b["ref_building"] > 0 and not b["matched"]]
    # Scored over its own cells: 4 of its 16 cells covered, nothing outside it.
    assert len(unmatched) == 1
    assert unmatched[0]["comp_2d"] == pytest.approx(4 / 16) and unmatched[0]["test_building"] == -1


def test_reference_building_ids_split_touching_buildings():
    dsm, dtm, mask = scene()
    ids = np.where(mask, 1, 0)
    ids[3:7, 5:7] = 2                             # two houses sharing a wall
    s = evaluate_reconstruction(dsm, dtm, mask, dsm, mask, CELL, ref_ids=ids, test_ids=ids)
    assert s.n_ref_buildings == 2 and s.n_matched == 2
    s = evaluate_reconstruction(dsm, dtm, mask, dsm, mask, CELL)
    assert s.n_ref_buildings == 1


def test_alignment_finds_a_known_shift_and_z_offset():
    dsm, dtm, mask = scene(rows=60, cols=60, box=(20, 32, 15, 27))
    dsm = dsm + np.where(mask, np.arange(60)[None, :] * 0.1, 0.0)   # a sloped roof
    test = shift_grid(dsm, 5, -7, 10.0) + 0.8
    tmask = shift_grid(mask, 5, -7, False)
    d_row, d_col, dz = align_test_to_reference(dsm, test, CELL, max_shift_m=10.0)
    assert (d_row, d_col) == (-5, 7)
    assert dz == pytest.approx(-0.8)
    s = evaluate_reconstruction(dsm, dtm, mask, test, tmask, CELL, align=True)
    assert s.shift_cells == (-5, 7)
    assert s.shift_m[:2] == pytest.approx((7 * CELL, 5 * CELL))
    assert s.iou_2d == pytest.approx(1.0) and s.iou_3d == pytest.approx(1.0)
    unaligned = evaluate_reconstruction(dsm, dtm, mask, test, tmask, CELL)
    assert unaligned.iou_2d < 0.6


def test_roof_shape_accuracy_and_confusion():
    truth = np.array([0, 0, 0, 1, 1, 2, 2, 3, 255, 255])
    pred = np.array([0, 0, 1, 1, 255, 2, 3, 3, 0, 1])
    accuracy, recall, confusion = roof_shape_accuracy(truth, pred)
    # 8 scored points (two without truth); correct: 0,0,1,2,3 -> 5; the 255 prediction is wrong.
    assert accuracy == pytest.approx(5 / 8)
    assert recall == pytest.approx([2 / 3, 1 / 2, 1 / 2, 1.0])
    assert confusion[0, 1] == 1 and confusion[2, 3] == 1 and confusion.sum() == 7
    _, recall, _ = roof_shape_accuracy(np.array([0, 0]), np.array([0, 1]))
    assert np.isnan(recall[3])
    with pytest.raises(RoofReconError):
        roof_shape_accuracy(np.array([0, 1]), np.array([0]))


def test_building_shape_accuracy_by_majority():
    building = np.array([0, 0, 0, 1, 1, 1, 2, 2, -1, 3])
    truth = np.array([1, 1, 0, 3, 3, 3, 0, 0, 2, 255])
    pred = np.array([1, 0, 0, 2, 2, 3, 255, 255, 2, 0])
    # Building 0: truth mostly sloped, prediction mostly flat: wrong.
    # Building 1: truth spherical, prediction mostly cylindrical: wrong. Building 2: no prediction:
    # wrong. Point of building -1 and building 3 (no truth) are left out. 0 of 3 right.
    assert building_shape_accuracy(building, truth, pred) == 0.0
    pred[1] = 1                                   # building 0 now mostly sloped
    pred[3] = 3                                   # building 1 now mostly spherical
    assert building_shape_accuracy(building, truth, pred) == pytest.approx(2 / 3)
    assert np.isnan(building_shape_accuracy(building[:0], truth[:0], pred[:0]))


def test_group_percentile_matches_numpy():
    rng = np.random.default_rng(3)
    values = rng.normal(size=200)
    groups = rng.integers(0, 5, 200)
    got = group_percentile(values, groups, 6, 68.0)
    for g in range(5):
        assert got[g] == pytest.approx(np.percentile(values[groups == g], 68.0))
    assert np.isnan(got[5])


def test_scores_as_dict_is_json_and_grid_mismatch_is_refused():
    dsm, dtm, mask = scene()
    s = evaluate_reconstruction(dsm, dtm, mask, dsm, np.zeros_like(mask), CELL,
                                truth_shapes=np.array([0, 1]), predicted_shapes=np.array([0, 0]))
    d = json.loads(json.dumps(s.as_dict()))
    assert d["corr_2d"] is None and d["comp_2d"] == 0.0     # nothing predicted: correctness undefined
    assert d["shape_accuracy"] == 0.5 and len(d["confusion"]) == 4
    with pytest.raises(RoofReconError):
        evaluate_reconstruction(dsm, dtm, mask, dsm[:5], mask[:5], CELL)


def test_synthetic_truth_against_itself_and_shifted():
    """CORE3D-style sanity figure on the generator's own truth rasters."""
    synthetic_scene = pytest.importorskip("roofrecon.core.synthetic.scene")
    scene = synthetic_scene.generate_scene(seed=3, size_m=40.0)
    dsm, dtm = scene.truth_dsm.array, scene.truth_dtm.array
    mask = scene.truth_mask.array > 0
    cell = scene.truth_dsm.cell_size
    s = evaluate_reconstruction(dsm, dtm, mask, dsm, mask, cell)
    assert [s.comp_2d, s.corr_2d, s.iou_2d, s.comp_3d, s.corr_3d, s.iou_3d] == pytest.approx([1.0] * 6)
    assert s.height_error_68_m == 0.0 and s.n_matched == s.n_ref_buildings >= 1
    moved = evaluate_reconstruction(dsm, dtm, mask, shift_grid(dsm, 0, 4, np.nan), shift_grid(mask, 0, 4, False),
                                    cell)
    assert moved.iou_2d < 1.0
    found = evaluate_reconstruction(dsm, dtm, mask, shift_grid(dsm, 0, 4, np.nan),
                                    shift_grid(mask, 0, 4, False), cell, align=True)
    assert found.shift_cells == (0, -4) and found.iou_2d == pytest.approx(1.0)
