"""Evaluation of a reconstruction against lidar truth (the paper's section 5, Bosch et al. 2017 / CORE3D).

2D: pixel counts of the building masks. 3D: heights above the reference DTM,
h = DSM - DTM_ref for both; TP = sum min(h_ref, max(h_test, 0)),
FN = sum (h_ref - TP), FP = sum (h_test+ - TP) + sum |h_test-|.
Completeness = TP/(TP+FN), correctness = TP/(TP+FP), IoU = TP/(TP+FN+FP).
Cells where the reference (DSM, DTM or mask) has no data are left out of every
figure; cells where the test DSM has no data count as "no building" there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np
from scipy import ndimage

from ..errors import RoofReconError
from .alignment import align_test_to_reference, shift_grid
from ..point_cloud import ROOF_SHAPES, SHAPE_NONE

HEIGHT_ERROR_PERCENTILE = 68.0   # CORE3D's "68th percentile" (1 sigma) height error
MATCH_IOU = 0.5                  # a test building matches a reference building at IoU >= 0.5


@dataclass
class ReconstructionScores:
    comp_2d: float
    corr_2d: float
    iou_2d: float
    comp_3d: float
    corr_3d: float
    iou_3d: float
    height_error_68_m: float
    n_ref_buildings: int
    n_test_buildings: int
    n_matched: int
    per_building: List[dict]
    shape_accuracy: Optional[float] = None
    confusion: Optional[np.ndarray] = None
    shape_recall: Optional[np.ndarray] = None
    shift_m: Tuple[float, float, float] = (0.0, 0.0, 0.0)   # dx, dy, dz applied to the test
    shift_cells: Tuple[int, int] = (0, 0)                   # d_row, d_col applied to the test
    counts: Dict[str, float] = field(default_factory=dict)  # TP/FN/FP in m2 (2D) and m3 (3D)

    def as_dict(self) -> dict:
        """JSON-ready: NaN becomes None, arrays become lists."""
        def clean(v):
            if isinstance(v, np.ndarray):
                return [clean(x) for x in v.tolist()]
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, (np.integer,)):
                return int(v)
            if isinstance(v, (float, np.floating)):
                return None if not math.isfinite(float(v)) else float(v)
            return v
        return {k: clean(getattr(self, k)) for k in self.__dataclass_fields__}


def _ratio(num: float, den: float) -> float:
    return float(num / den) if den > 0 else float("nan")


def completeness_correctness_iou(tp: float, fn: float, fp: float) -> Tuple[float, float, float]:
    """(TP/(TP+FN), TP/(TP+FP), TP/(TP+FN+FP)); NaN where nothing is there to score."""
    return _ratio(tp, tp + fn), _ratio(tp, tp + fp), _ratio(tp, tp + fn + fp)


def pixel_counts_2d(ref_mask: np.ndarray, test_mask: np.ndarray, valid: np.ndarray) -> Tuple[int, int, int]:
    """TP, FN, FP building cells of two masks over the valid cells."""
    ref = ref_mask & valid
    test = test_mask & valid
    return int(np.sum(ref & test)), int(np.sum(ref & ~test)), int(np.sum(test & ~ref))


def object_heights(dsm: np.ndarray, ref_dtm: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """h = DSM - reference DTM inside the mask, 0 elsewhere and where the DSM has no data."""
    h = np.where(mask & np.isfinite(dsm), dsm.astype(np.float64) - ref_dtm, 0.0)
    return np.where(np.isfinite(h), h, 0.0)


def volume_terms_3d(h_ref: np.ndarray, h_test: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-cell TP, FN, FP heights (m) of Bosch et al.'s 3D metric."""
    # A reference below its own DTM is a truth artefact, not volume to recover.
    h_ref = np.maximum(h_ref, 0.0)
    above = np.maximum(h_test, 0.0)
    tp = np.minimum(h_ref, above)
    return tp, h_ref - tp, (above - tp) + np.maximum(-h_test, 0.0)


def height_error_68(ref_dsm: np.ndarray, test_dsm: np.ndarray, cells: Optional[np.ndarray] = None) -> float:
    """68th percentile of |test DSM - reference DSM| (over `cells`, default all) where both hold data."""
    d = np.abs(test_dsm.astype(np.float64) - ref_dsm)
    d = d[cells] if cells is not None else d.ravel()
    d = d[np.isfinite(d)]
    return float(np.percentile(d, HEIGHT_ERROR_PERCENTILE)) if d.size else float("nan")


def group_percentile(values: np.ndarray, groups: np.ndarray, n_groups: int, q: float) -> np.ndarray:
    """np.percentile(values[groups == g], q) for every g in 0..n_groups-1 at once (NaN if empty)."""
    out = np.full(n_groups, np.nan)
    if values.size == 0:
        return out
    order = np.lexsort((values, groups))
    v, g = values[order], groups[order]
    n = np.bincount(g, minlength=n_groups)
    start = np.concatenate([[0], np.cumsum(n)[:-1]])
    has = n > 0
    pos = (q / 100.0) * (n[has] - 1)
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, n[has] - 1)
    frac = pos - lo
    out[has] = v[start[has] + lo] * (1 - frac) + v[start[has] + hi] * frac
    return out


def building_labels(mask: np.ndarray, ids: Optional[np.ndarray], valid: np.ndarray,
                    min_cells: int) -> Tuple[np.ndarray, int]:
    """Labels 1..n of the buildings in a mask (its connected components, or the ids given on the
    mask's cells: any id, 0 included, names a building where the mask says there is one)."""
    if ids is None:
        labels, n = ndimage.label(mask & valid)
    else:
        inside = mask & valid
        labels = np.zeros(mask.shape, np.int64)
        if inside.any():
            labels[inside] = np.unique(np.asarray(ids)[inside], return_inverse=True)[1].reshape(-1) + 1
        n = int(labels.max())
    if min_cells > 1 and n:
        small = np.bincount(labels.ravel(), minlength=n + 1) < min_cells
        small[0] = True
        keep = np.cumsum(~small) * ~small
        labels, n = keep[labels], int((~small).sum())
    return labels.astype(np.int64), int(n)


def match_buildings(ref_labels: np.ndarray, n_ref: int, test_labels: np.ndarray, n_test: int,
                    min_iou: float = MATCH_IOU) -> Tuple[np.ndarray, np.ndarray]:
    """One-to-one matches at IoU >= min_iou: (test label per reference label, its IoU); 0 = unmatched."""
    both = (ref_labels > 0) & (test_labels > 0)
    pair = ref_labels[both] * (n_test + 1) + test_labels[both]
    pairs, inter = np.unique(pair, return_counts=True)
    r, t = pairs // (n_test + 1), pairs % (n_test + 1)
    area_r = np.bincount(ref_labels.ravel(), minlength=n_ref + 1)
    area_t = np.bincount(test_labels.ravel(), minlength=n_test + 1)
    iou = inter / (area_r[r] + area_t[t] - inter)
    match = np.zeros(n_ref + 1, np.int64)
    match_iou = np.zeros(n_ref + 1)
    taken = np.zeros(n_test + 1, bool)
    # Above 0.5 matches are unique anyway; greedy order settles ties at exactly min_iou.
    for k in np.argsort(-iou, kind="stable"):
        if iou[k] < min_iou:
            break
        if match[r[k]] == 0 and not taken[t[k]]:
            match[r[k]], match_iou[r[k]], taken[t[k]] = t[k], iou[k], True
    return match, match_iou


def per_building_scores(ref_labels, n_ref, test_labels, n_test, match, tp2, fn2, fp2,
                        tp3, fn3, fp3, abs_ddsm, cell_area_m2) -> List[dict]:
    """Scores of each reference building over its cells plus those of its matched test building."""
    test_to_ref = np.zeros(n_test + 1, np.int64)
    test_to_ref[match[1:]] = np.arange(1, n_ref + 1)
    test_to_ref[0] = 0
    region = np.where(ref_labels > 0, ref_labels, test_to_ref[test_labels]).ravel()
    size = n_ref + 1

    def total(values):
        return np.bincount(region, weights=np.asarray(values, np.float64).ravel(), minlength=size)

    s = {k: total(v) for k, v in dict(tp2=tp2, fn2=fn2, fp2=fp2, tp3=tp3, fn3=fn3, fp3=fp3).items()}
    ok = np.isfinite(abs_ddsm.ravel()) & (region > 0)
    h68 = group_percentile(abs_ddsm.ravel()[ok], region[ok], size, HEIGHT_ERROR_PERCENTILE)
    area_r = np.bincount(ref_labels.ravel(), minlength=size)
    area_t = np.bincount(test_labels.ravel(), minlength=n_test + 1)
    records = []
    for b in range(1, size):
        c2 = completeness_correctness_iou(s["tp2"][b], s["fn2"][b], s["fp2"][b])
        c3 = completeness_correctness_iou(s["tp3"][b], s["fn3"][b], s["fp3"][b])
        records.append(dict(ref_building=b, test_building=int(match[b]) or -1, matched=bool(match[b]),
                            area_ref_m2=float(area_r[b] * cell_area_m2),
                            area_test_m2=float(area_t[match[b]] * cell_area_m2) if match[b] else 0.0,
                            comp_2d=c2[0], corr_2d=c2[1], iou_2d=c2[2],
                            comp_3d=c3[0], corr_3d=c3[1], iou_3d=c3[2],
                            height_error_68_m=float(h68[b]), fn_area_m2=float(s["fn2"][b] * cell_area_m2),
                            fp_area_m2=float(s["fp2"][b] * cell_area_m2)))
    # An unmatched test building: its cells off every reference building are invented (FP).
    fp_t = np.bincount(np.asarray(test_labels).ravel()[np.asarray(fp2).ravel()], minlength=n_test + 1)
    for t in np.flatnonzero(~np.isin(np.arange(n_test + 1), match) & (np.arange(n_test + 1) > 0)):
        records.append(dict(ref_building=-1, test_building=int(t), matched=False, area_ref_m2=0.0,
                            area_test_m2=float(area_t[t] * cell_area_m2), comp_2d=float("nan"),
                            corr_2d=float(1.0 - fp_t[t] / max(area_t[t], 1)), iou_2d=0.0,
                            comp_3d=float("nan"), corr_3d=float("nan"), iou_3d=0.0,
                            height_error_68_m=float("nan"), fn_area_m2=0.0,
                            fp_area_m2=float(fp_t[t] * cell_area_m2)))
    return records


def roof_shape_accuracy(truth: np.ndarray, predicted: np.ndarray) -> Tuple[float, np.ndarray, np.ndarray]:
    """Per-point roof-shape accuracy, per-class recall (NaN for absent classes) and the 4x4 confusion.

    Points without a true shape (255) are left out; a point without a prediction counts as wrong
    (it has no column in the confusion matrix, so rows may sum to more than the matrix shows).
    """
    truth = np.asarray(truth).ravel()
    predicted = np.asarray(predicted).ravel()
    if truth.shape != predicted.shape:
        raise RoofReconError(f"Roof shape truth has {truth.size} points, prediction {predicted.size}")
    k = len(ROOF_SHAPES)
    scored = (truth != SHAPE_NONE) & (truth < k)
    t = truth[scored].astype(np.int64)
    p = predicted[scored].astype(np.int64)
    known = p < k
    confusion = np.bincount(t[known] * k + p[known], minlength=k * k).reshape(k, k)
    n_true = np.bincount(t, minlength=k)
    recall = np.where(n_true > 0, np.diag(confusion) / np.maximum(n_true, 1), np.nan)
    accuracy = _ratio(np.trace(confusion), t.size)
    return accuracy, recall, confusion


def building_shape_accuracy(building_id: np.ndarray, truth: np.ndarray, predicted: np.ndarray) -> float:
    """Share of buildings whose most frequent predicted shape is their most frequent true shape
    (the paper's "buildings assigned a correct shape"); points without truth or building are left out."""
    building_id = np.asarray(building_id).ravel()
    truth = np.asarray(truth).ravel()
    predicted = np.asarray(predicted).ravel()
    k = len(ROOF_SHAPES)
    scored = (building_id >= 0) & (truth < k)
    if not scored.any():
        return float("nan")
    _, b = np.unique(building_id[scored], return_inverse=True)
    n = int(b.max()) + 1
    true_votes = np.bincount(b * k + truth[scored].astype(np.int64), minlength=n * k).reshape(n, k)
    p = predicted[scored].astype(np.int64)
    known = p < k
    pred_votes = np.bincount(b[known] * k + p[known], minlength=n * k).reshape(n, k)
    right = (pred_votes.sum(axis=1) > 0) & (pred_votes.argmax(axis=1) == true_votes.argmax(axis=1))
    return float(right.mean())


def evaluate_reconstruction(ref_dsm: np.ndarray, ref_dtm: np.ndarray, ref_mask: np.ndarray,
                            test_dsm: np.ndarray, test_mask: np.ndarray, cell_size_m: float,
                            ref_valid: Optional[np.ndarray] = None,
                            test_valid: Optional[np.ndarray] = None,
                            ref_ids: Optional[np.ndarray] = None,
                            test_ids: Optional[np.ndarray] = None,
                            truth_shapes: Optional[np.ndarray] = None,
                            predicted_shapes: Optional[np.ndarray] = None,
                            align: bool = False, max_shift_m: float = 10.0,
                            min_building_area_m2: float = 0.0) -> ReconstructionScores:
    """All scores of a test DSM + mask against the reference, on one grid of `cell_size_m` cells.

    NaN marks nodata in the float rasters; `ref_valid`/`test_valid` add further nodata.
    `ref_ids`/`test_ids` name the buildings of the masks' cells for per-building matching instead of
    the masks' connected components. With `align`, the test is first shifted by the
    whole-cell XY offset (up to max_shift_m) and the median Z offset that fit it best.
    """
    ref_dsm = np.asarray(ref_dsm, np.float64)
    ref_dtm = np.asarray(ref_dtm, np.float64)
    test_dsm = np.asarray(test_dsm, np.float64)
    ref_mask = np.asarray(ref_mask, bool)
    test_mask = np.asarray(test_mask, bool)
    shapes = {a.shape for a in (ref_dsm, ref_dtm, ref_mask, test_dsm, test_mask)}
    if len(shapes) != 1:
        raise RoofReconError(f"Reference and test rasters must share one grid, got shapes {sorted(shapes)}")
    if not cell_size_m > 0:
        raise RoofReconError(f"Cell size must be positive, got {cell_size_m}")
    valid = np.isfinite(ref_dsm) & np.isfinite(ref_dtm)
    if ref_valid is not None:
        valid &= np.asarray(ref_valid, bool)
    t_ok = np.isfinite(test_dsm) if test_valid is None else np.isfinite(test_dsm) & test_valid
    test_dsm = np.where(t_ok, test_dsm, np.nan)
    test_mask = test_mask & t_ok
    shift_cells, shift_m = (0, 0), (0.0, 0.0, 0.0)
    if align:
        focus = ndimage.binary_dilation(ref_mask | test_mask, iterations=max(1, int(2.0 / cell_size_m)))
        dr, dc, dz = align_test_to_reference(ref_dsm, test_dsm, cell_size_m, max_shift_m,
                                             ref_valid=valid, focus=focus)
        test_dsm, test_mask, test_ids = apply_alignment(test_dsm, test_mask, test_ids, dr, dc, dz)
        shift_cells, shift_m = (dr, dc), (dc * cell_size_m, -dr * cell_size_m, dz)
    ref_mask = ref_mask & valid
    test_mask = test_mask & valid
    # Only cells of a building (reference or test) carry any term: score those, as 1-D arrays.
    cells = np.flatnonzero(ref_mask | test_mask)
    r_in, t_in = ref_mask.ravel()[cells], test_mask.ravel()[cells]
    tp2, fn2, fp2 = r_in & t_in, r_in & ~t_in, t_in & ~r_in
    dtm_c, ref_c, test_c = ref_dtm.ravel()[cells], ref_dsm.ravel()[cells], test_dsm.ravel()[cells]
    tp3, fn3, fp3 = volume_terms_3d(object_heights(ref_c, dtm_c, r_in), object_heights(test_c, dtm_c, t_in))
    area = cell_size_m ** 2
    counts = dict(tp_2d_m2=tp2.sum() * area, fn_2d_m2=fn2.sum() * area, fp_2d_m2=fp2.sum() * area,
                  tp_3d_m3=tp3.sum() * area, fn_3d_m3=fn3.sum() * area, fp_3d_m3=fp3.sum() * area)
    c2 = completeness_correctness_iou(tp2.sum(), fn2.sum(), fp2.sum())
    c3 = completeness_correctness_iou(tp3.sum(), fn3.sum(), fp3.sum())
    abs_ddsm = np.abs(test_c - ref_c)
    h68 = height_error_68(ref_c, test_c)

    min_cells = int(np.ceil(min_building_area_m2 / area))
    ref_labels, n_ref = building_labels(ref_mask, ref_ids, valid, min_cells)
    test_labels, n_test = building_labels(test_mask, test_ids, valid, min_cells)
    ref_labels, test_labels = ref_labels.ravel()[cells], test_labels.ravel()[cells]
    match, _ = match_buildings(ref_labels, n_ref, test_labels, n_test)
    records = per_building_scores(ref_labels, n_ref, test_labels, n_test, match, tp2, fn2, fp2,
                                  tp3, fn3, fp3, abs_ddsm, area)
    accuracy = recall = confusion = None
    if truth_shapes is not None and predicted_shapes is not None:
        accuracy, recall, confusion = roof_shape_accuracy(truth_shapes, predicted_shapes)
    return ReconstructionScores(*c2, *c3, h68, n_ref, n_test, int((match > 0).sum()), records,
                                accuracy, confusion, recall, shift_m, shift_cells,
                                {k: float(v) for k, v in counts.items()})


def apply_alignment(test_dsm: np.ndarray, test_mask: np.ndarray, test_ids: Optional[np.ndarray],
                    d_row: int, d_col: int, dz: float):
    """The test rasters moved by a whole-cell XY shift and a vertical offset."""
    dsm = shift_grid(np.asarray(test_dsm, np.float64), d_row, d_col, np.nan) + dz
    mask = shift_grid(np.asarray(test_mask, bool), d_row, d_col, False)
    ids = None if test_ids is None else shift_grid(np.asarray(test_ids), d_row, d_col, -1)
    return dsm, mask, ids


def error_class_map(ref_mask: np.ndarray, test_mask: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """0 nodata, 1 TN, 2 TP, 3 FN, 4 FP: the 2D error map the report draws."""
    out = np.ones(ref_mask.shape, np.uint8)
    out[ref_mask & test_mask] = 2
    out[ref_mask & ~test_mask] = 3
    out[test_mask & ~ref_mask] = 4
    out[~valid] = 0
    return out
