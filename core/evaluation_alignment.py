"""Registration of a test DSM to the reference before scoring (CORE3D's XY search, then median Z).

CORE3D aligned each submission to the lidar truth by searching horizontal
offsets up to 10 m and then removing the median vertical offset, so that a
georeferencing error is not charged to the reconstruction itself.
"""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from .errors import RoofReconError


def shift_grid(array: np.ndarray, d_row: int, d_col: int, fill) -> np.ndarray:
    """`array` moved by whole cells: out[r, c] = array[r - d_row, c - d_col]; uncovered cells get `fill`."""
    rows, cols = array.shape
    out = np.full(array.shape, fill, dtype=array.dtype)
    if abs(d_row) >= rows or abs(d_col) >= cols:
        return out
    src_r = slice(max(-d_row, 0), rows - max(d_row, 0))
    dst_r = slice(max(d_row, 0), rows - max(-d_row, 0))
    src_c = slice(max(-d_col, 0), cols - max(d_col, 0))
    dst_c = slice(max(d_col, 0), cols - max(-d_col, 0))
    out[dst_r, dst_c] = array[src_r, src_c]
    return out


def _misfit(ref_dsm: np.ndarray, ref_ok: np.ndarray, test_dsm: np.ndarray, test_ok: np.ndarray,
            d_row: int, d_col: int, min_overlap: int) -> float:
    """Mean |dDSM| after removing the median offset, over cells valid in both after the shift."""
    moved = shift_grid(test_dsm, d_row, d_col, np.nan)
    ok = ref_ok & shift_grid(test_ok, d_row, d_col, False)
    if ok.sum() < min_overlap:
        return np.inf
    d = moved[ok] - ref_dsm[ok]
    return float(np.mean(np.abs(d - np.median(d))))


def align_test_to_reference(ref_dsm: np.ndarray, test_dsm: np.ndarray, cell_size_m: float,
                            max_shift_m: float = 10.0, ref_valid: Optional[np.ndarray] = None,
                            test_valid: Optional[np.ndarray] = None,
                            focus: Optional[np.ndarray] = None) -> Tuple[int, int, float]:
    """Whole-cell (d_row, d_col) shift of the test DSM and the vertical offset dz (added to it).

    Coarse-to-fine search: candidate shifts on a grid of `step` cells over
    +-max_shift_m, then +-step around the best at half the step, down to one
    cell. `focus` (e.g. the union of the building masks, dilated) restricts the
    misfit to the cells that carry the signal; flat ground matches at any shift.
    """
    if not cell_size_m > 0:
        raise RoofReconError(f"Cell size must be positive, got {cell_size_m}")
    ref_dsm = np.asarray(ref_dsm, dtype=np.float64)
    test_dsm = np.asarray(test_dsm, dtype=np.float64)
    ref_ok = np.isfinite(ref_dsm) if ref_valid is None else (ref_valid & np.isfinite(ref_dsm))
    test_ok = np.isfinite(test_dsm) if test_valid is None else (test_valid & np.isfinite(test_dsm))
    if focus is not None:
        ref_ok = ref_ok & focus
    max_cells = int(np.floor(max_shift_m / cell_size_m))
    min_overlap = max(int(0.25 * ref_ok.sum()), 1)
    best = (0, 0)
    best_cost = _misfit(ref_dsm, ref_ok, test_dsm, test_ok, 0, 0, min_overlap)
    step = max(1, int(2 ** np.floor(np.log2(max(max_cells, 1) / 4.0))) if max_cells >= 4 else 1)
    centre, reach = (0, 0), max_cells
    while max_cells > 0:
        offsets = np.arange(-(reach // step) * step, reach + 1, step)
        for dr in centre[0] + offsets:
            for dc in centre[1] + offsets:
                if max(abs(dr), abs(dc)) > max_cells or (dr, dc) == best:
                    continue
                cost = _misfit(ref_dsm, ref_ok, test_dsm, test_ok, int(dr), int(dc), min_overlap)
                if cost < best_cost - 1e-12:
                    best, best_cost = (int(dr), int(dc)), cost
        if step == 1:
            break
        centre, reach, step = best, step, step // 2
    moved = shift_grid(test_dsm, best[0], best[1], np.nan)
    ok = ref_ok & shift_grid(test_ok, best[0], best[1], False)
    dz = float(np.median(ref_dsm[ok] - moved[ok])) if ok.any() else 0.0
    return best[0], best[1], dz
