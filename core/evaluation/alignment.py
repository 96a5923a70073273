"""Registration of a test DSM to the reference before scoring (CORE3D's XY search, then median Z).

CORE3D aligned each submission to the lidar truth by searching horizontal
offsets up to 10 m and then removing the median vertical offset, so that a
georeferencing error is not charged to the reconstruction itself.
"""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from ..errors import RoofReconError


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


MAX_SAMPLE_CELLS = 250_000   # cells the misfit is computed on; plenty for a 2-parameter search


def _misfit(ref_values: np.ndarray, rows: np.ndarray, cols: np.ndarray, test_dsm: np.ndarray,
            test_ok: np.ndarray, d_row: int, d_col: int, min_overlap: int) -> float:
    """Mean |dDSM| after removing the median offset, over the sample cells valid in both after the shift."""
    r, c = rows - d_row, cols - d_col
    inside = (r >= 0) & (r < test_dsm.shape[0]) & (c >= 0) & (c < test_dsm.shape[1])
    r, c = np.where(inside, r, 0), np.where(inside, c, 0)
    ok = inside & test_ok[r, c]
    if ok.sum() < min_overlap:
        return np.inf
    d = test_dsm[r[ok], c[ok]] - ref_values[ok]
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
    The misfit is read at (at most MAX_SAMPLE_CELLS) sample cells, never by shifting whole rasters.
    """
    if not cell_size_m > 0:
        raise RoofReconError(f"Cell size must be positive, got {cell_size_m}")
    ref_dsm = np.asarray(ref_dsm, dtype=np.float64)
    test_dsm = np.asarray(test_dsm, dtype=np.float64)
    ref_ok = np.isfinite(ref_dsm) if ref_valid is None else (ref_valid & np.isfinite(ref_dsm))
    test_ok = np.isfinite(test_dsm) if test_valid is None else (test_valid & np.isfinite(test_dsm))
    if focus is not None:
        ref_ok = ref_ok & focus
    sample = np.flatnonzero(ref_ok)
    if len(sample) > MAX_SAMPLE_CELLS:  # an even stride keeps it deterministic and spread out
        sample = sample[np.linspace(0, len(sample) - 1, MAX_SAMPLE_CELLS).astype(np.int64)]
    rows, cols = np.unravel_index(sample, ref_dsm.shape)
    ref_values = ref_dsm.ravel()[sample]
    max_cells = int(np.floor(max_shift_m / cell_size_m))
    min_overlap = max(int(0.25 * len(sample)), 1)

    def cost(dr, dc):
        return _misfit(ref_values, rows, cols, test_dsm, test_ok, int(dr), int(dc), min_overlap)

    best, best_cost = (0, 0), cost(0, 0)
    step = max(1, int(2 ** np.floor(np.log2(max_cells / 4.0)))) if max_cells >= 4 else 1
    centre, reach = (0, 0), max_cells
    while max_cells > 0:
        offsets = np.arange(-(reach // step) * step, reach + 1, step)
        for dr in centre[0] + offsets:
            for dc in centre[1] + offsets:
                if max(abs(dr), abs(dc)) > max_cells or (dr, dc) == best:
                    continue
                c = cost(dr, dc)
                if c < best_cost - 1e-12:
                    best, best_cost = (int(dr), int(dc)), c
        if step == 1:
            break
        centre, reach, step = best, step, step // 2
    moved = shift_grid(test_dsm, best[0], best[1], np.nan)
    ok = ref_ok & shift_grid(test_ok, best[0], best[1], False)
    dz = float(np.median(ref_dsm[ok] - moved[ok])) if ok.any() else 0.0
    return best[0], best[1], dz
