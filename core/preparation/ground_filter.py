"""Ground and DTM: the Cloth Simulation Filter (Zhang et al. 2016, the paper's citation) and a
terrain raster with its voids filled by interpolation.

Satellite-stereo clouds are noisy (0.3 to 0.5 m RMS), so the cloth is not dropped on every point:
it is dropped on one low-quantile point per thinning cell, which takes the noise out of the cloth's
contact surface and cuts the work on dense lidar. Every point is then classified by its height above
the ground surface those cells define. Large areas run as overlapping tiles so a run can be canceled
between tiles and a cloth never spans more than a tile.
"""
from __future__ import annotations

import contextlib
import os
import sys
from typing import Optional, Tuple

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ..errors import RoofReconError
from ..parallel import one_blas_thread
from ..progress import NO_PROGRESS, Progress
from ..raster import Raster, grid_for_bounds

DTM_NODATA = -9999.0
TILE_CORE_M = 500.0       # tile side without its margin
TILE_MARGIN_M = 100.0     # more than half the widest building, so no cloth edge falls into a roof
THIN_CELL_SHARE = 0.75    # thinning cell side, times the cloth resolution
THIN_QUANTILE = 0.25      # which point of a thinning cell touches the cloth (low, but not the outlier)
RECENTRE_STEPS = 3        # passes moving the ground surface from the cloth to the middle of the noise
LOW_OUTLIER_M = 1.5       # points further below the ground surface are noise, not ground
LOW_OUTLIER_FLOOR_PERCENTILE = 25  # a cell is a low outlier below this percentile of the cells around, less LOW_OUTLIER_M
MAX_DTM_CELLS = 400_000_000  # a larger DTM would not fit in memory


def ground_filter(xyz: np.ndarray, cloth_resolution_m: float = 2.0, rigidness: int = 2,
                  class_threshold_m: float = 0.5, slope_smoothing: bool = False, iterations: int = 500,
                  time_step: float = 0.65, progress: Progress = NO_PROGRESS,
                  tiles_m: Optional[Tuple[float, float]] = None) -> np.ndarray:
    """Boolean (N,) ground flag of each point by the Cloth Simulation Filter (points far below the
    ground surface are low noise, not ground). The cloth hangs on tiles of TILE_CORE_M with a margin
    of TILE_MARGIN_M from the cloud's corner; `tiles_m` = (core, margin) anchors them to multiples of
    the core instead, so that a point's flag depends on the points of its tile only, not on where
    the cloud was cut (tiles of a city read with their neighbours)."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if len(xyz) == 0:
        raise RoofReconError("The point cloud is empty: nothing to filter")
    if not cloth_resolution_m > 0 or not class_threshold_m > 0 or iterations < 1:
        raise RoofReconError("Cloth resolution, class threshold and iterations must be positive")
    if rigidness not in (1, 2, 3):
        raise RoofReconError(f"Rigidness must be 1, 2 or 3, got {rigidness}")
    params = dict(cloth_resolution=float(cloth_resolution_m), rigidness=int(rigidness),
                  class_threshold=float(class_threshold_m), bSloopSmooth=bool(slope_smoothing),
                  interations=int(iterations), time_step=float(time_step))
    # About one point per cloth cell touches the cloth (a little denser: on steep terrain a full cell
    # lets roof edges down); the ground surface is then refined on finer cells.
    surface_cell = min(1.0, cloth_resolution_m / 2.0)
    cells, rep = _thin_low_quantile(xyz, THIN_CELL_SHARE * cloth_resolution_m)
    rep = rep[~_low_outliers(xyz[rep, 2], cells)]
    cells.key = cells.point_key[rep]
    rep_ground = _cloth_on_tiles(xyz[rep], params, progress.part(0.0, 0.9), tiles_m)

    # Ground surface on the cloth grid: ground cells' heights, the rest nearest-filled.
    grid = np.full(cells.shape, np.nan)
    g = rep[rep_ground]
    grid.flat[cells.key[rep_ground]] = xyz[g, 2]
    if not np.isfinite(grid).any():
        progress.info("The cloth touched no point: every point is above ground")
        return np.zeros(len(xyz), bool)
    surface = Raster(fill_voids(grid, linear=False), cells.transform)
    # The cloth rests on low points; re-centre the surface on the mean of the points near it so the
    # threshold counts from the middle of the ground's noise, not from its lower edge (stereo clouds
    # carry low outliers in shadows that the cloth would otherwise follow).
    band = 2.0 * class_threshold_m
    for step in range(RECENTRE_STEPS):
        height = xyz[:, 2] - surface.sample_bilinear(xyz[:, :2])
        near = np.abs(height) <= band
        if not near.any():
            break
        surface = dtm_from_ground(xyz[near], surface.bounds, surface_cell, linear_fill=False)
        progress.update(0.9 + 0.1 * (step + 1) / RECENTRE_STEPS)
    height = xyz[:, 2] - surface.sample_bilinear(xyz[:, :2])
    return (height <= class_threshold_m) & (height >= -max(3.0 * class_threshold_m, LOW_OUTLIER_M))


class _Cells:
    """Cell key of every point on a north-up grid."""

    def __init__(self, xy: np.ndarray, cell_m: float):
        self.transform, self.shape = grid_for_bounds(xy[:, 0].min(), xy[:, 1].min(), xy[:, 0].max(),
                                                     xy[:, 1].max(), cell_m)
        row, col, _ = Raster(np.zeros(self.shape, np.uint8), self.transform).cell_index(xy)
        self.point_key = row * self.shape[1] + col
        self.key = None  # keys of the representative points, set by _thin_low_quantile


def _thin_low_quantile(xyz: np.ndarray, cell_m: float) -> Tuple[_Cells, np.ndarray]:
    """One point per occupied cell: the one at THIN_QUANTILE of the cell's heights."""
    cells = _Cells(xyz[:, :2], cell_m)
    order = np.lexsort((xyz[:, 2], cells.point_key))
    keys = cells.point_key[order]
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    counts = np.diff(np.r_[starts, len(keys)])
    rep = order[starts + np.floor(THIN_QUANTILE * (counts - 1)).astype(np.int64)]
    cells.key = keys[starts]
    return cells, rep


def _low_outliers(z: np.ndarray, cells: _Cells, window: int = 5) -> np.ndarray:
    """Cell heights LOW_OUTLIER_M below the lower quartile of their window x window cells: one
    such point props the rigid cloth up like a tent pole and lifts the ground off it around."""
    grid = np.full(cells.shape, np.nan)
    grid.flat[cells.key] = z
    grid = fill_voids(grid, linear=False)
    floor = ndimage.percentile_filter(grid, LOW_OUTLIER_FLOOR_PERCENTILE, size=window, mode="nearest")
    return z < floor.flat[cells.key] - LOW_OUTLIER_M


def _cloth_on_tiles(xyz: np.ndarray, params: dict, progress: Progress,
                    tiles_m: Optional[Tuple[float, float]] = None) -> np.ndarray:
    """CSF ground flags, computed on overlapping tiles; each point takes the flag of its tile core."""
    core_m, margin_m = tiles_m or (TILE_CORE_M, TILE_MARGIN_M)
    lo = xyz[:, :2].min(axis=0)
    hi = xyz[:, :2].max(axis=0)
    if tiles_m is not None:
        lo = np.floor(lo / core_m) * core_m
    n_tiles = np.maximum(np.ceil((hi - lo) / core_m).astype(int), 1)
    ground = np.zeros(len(xyz), bool)
    total = int(n_tiles.prod())
    done = 0
    for i in range(n_tiles[0]):
        for j in range(n_tiles[1]):
            core_lo = lo + np.array([i, j]) * core_m
            core_hi = np.where(np.array([i, j]) == n_tiles - 1, hi + 1.0, core_lo + core_m)
            in_tile = np.all((xyz[:, :2] >= core_lo - margin_m) & (xyz[:, :2] < core_hi + margin_m), axis=1)
            idx = np.flatnonzero(in_tile)
            in_core = np.all((xyz[idx, :2] >= core_lo) & (xyz[idx, :2] < core_hi), axis=1)
            if in_core.any():
                flags = _cloth_simulation(xyz[idx], params)
                ground[idx[in_core]] = flags[in_core]
            done += 1
            progress.update(done / total)
    return ground


def _cloth_simulation(xyz: np.ndarray, params: dict) -> np.ndarray:
    import CSF  # cloth-simulation-filter, imported late so core imports without it

    if len(xyz) < 3:
        return np.ones(len(xyz), bool)
    from threadpoolctl import threadpool_limits

    csf = CSF.CSF()
    for name, value in params.items():
        setattr(csf.params, name, value)
    local = xyz - xyz.min(axis=0)  # the cloth works in a local frame: keep UTM offsets out of it
    ground, off_ground = CSF.VecInt(), CSF.VecInt()
    # One OpenMP thread: the cloth's parallel time steps race, and flags changed from run to run
    # (6 of 150,000 points of the same input); with one thread the same input gives the same ground.
    with _quiet_stdout(), threadpool_limits(limits=1, user_api="openmp"):
        csf.setPointCloud(local)
        csf.do_filtering(ground, off_ground, False)
    # The SWIG vectors convert element by element: convert the shorter one.
    if len(ground) <= len(off_ground):
        flags = np.zeros(len(xyz), bool)
        flags[np.fromiter(ground, np.int64, len(ground))] = True
    else:
        flags = np.ones(len(xyz), bool)
        flags[np.fromiter(off_ground, np.int64, len(off_ground))] = False
    return flags


@contextlib.contextmanager
def _quiet_stdout():
    """CSF prints its progress with printf: keep it out of qgis_process's (JSON) standard output."""
    try:
        sys.stdout.flush()
        fd = sys.__stdout__.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


def ground_outside_buildings(xyz: np.ndarray, ground: np.ndarray, mask: Raster,
                             progress: Progress = NO_PROGRESS, margin_m: float = 2.0) -> np.ndarray:
    """The ground flag with the points inside the building mask (cells > 0), or within margin_m of
    it, cleared.

    The cloth takes low roofs for ground where a house is built into a slope (its uphill side stands
    at ground level); the DTM under it would then carry the roof and push the house below the height
    threshold of the building points. With a footprint mask, the terrain under a building is
    interpolated from the ground around it instead, as DTM production does with footprints. The
    margin keeps out the roof edges that stereo matching smears into the ground beside a building:
    they lift the interpolated terrain under it (real tiles made satellite-like: median 0.3-0.7 m too
    high under buildings, 0.0-0.3 m with the 2 m margin). When the mask and its margin cover every
    ground point, the mask alone is used, and when it covers them all too, the flag is returned
    unchanged, with a warning."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    in_building, inside = mask.set_at(xyz[:, :2])
    if not inside.any():
        raise RoofReconError("The building mask does not overlap the point cloud")
    near = in_building
    if margin_m > 0:
        row, col, on_grid = mask.cell_index(xyz[:, :2])
        # only the mask's window under the ground points (a city-wide mask may be far larger than a tile)
        pad = int(np.ceil(margin_m / mask.cell_size)) + 1
        r0, c0 = max(int(row[on_grid].min()) - pad, 0), max(int(col[on_grid].min()) - pad, 0)
        r1, c1 = int(row[on_grid].max()) + pad + 1, int(col[on_grid].max()) + pad + 1
        window = mask.array[r0:r1, c0:c1]
        with np.errstate(invalid="ignore"):
            cells = mask.holds_data(window) & (window > 0)
        grown = ndimage.distance_transform_edt(~cells) * mask.cell_size <= margin_m
        rr, cc = np.clip(row - r0, 0, grown.shape[0] - 1), np.clip(col - c0, 0, grown.shape[1] - 1)
        near = in_building | (on_grid & grown[rr, cc])
    kept = ground & ~near
    if not kept.any():
        kept = ground & ~in_building
    if not kept.any():
        progress.info("Every ground point lies inside the building mask: the mask is not used for the DTM")
        return ground
    progress.info(f"{int(np.count_nonzero(ground & ~kept))} ground points inside the building mask or "
                  f"within {margin_m:g} m of it left out of the DTM")
    return kept


def dtm_from_ground(ground_xyz: np.ndarray, bounds: Tuple[float, float, float, float],
                    cell_size_m: float = 0.5, crs_wkt: Optional[str] = None,
                    smoothing_cells: int = 3, linear_fill: bool = True) -> Raster:
    """Float32 DTM over `bounds`: mean ground height per cell (averaged over smoothing_cells x
    smoothing_cells to tame stereo noise), voids filled by linear interpolation (nearest outside)."""
    ground_xyz = np.asarray(ground_xyz, dtype=np.float64).reshape(-1, 3)
    xmin, ymin, xmax, ymax = bounds
    if not (xmax > xmin and ymax > ymin):
        raise RoofReconError(f"Empty DTM extent {bounds}")
    transform, shape = grid_for_bounds(xmin, ymin, xmax, ymax, cell_size_m)
    if shape[0] * shape[1] > MAX_DTM_CELLS:
        raise RoofReconError(f"A DTM of {shape[1]} x {shape[0]} cells is too large; use larger cells")
    probe = Raster(np.zeros(shape, np.uint8), transform)
    row, col, inside = probe.cell_index(ground_xyz[:, :2])
    if not inside.any():
        raise RoofReconError("No ground point lies inside the DTM extent: cannot build a terrain model")
    key = row[inside] * shape[1] + col[inside]
    z = ground_xyz[inside, 2]
    offset = float(np.median(z))  # sums in a local frame keep float precision at any height datum
    total = np.bincount(key, weights=z - offset, minlength=shape[0] * shape[1]).reshape(shape)
    count = np.bincount(key, minlength=shape[0] * shape[1]).reshape(shape).astype(np.float64)
    if smoothing_cells > 1:
        total = ndimage.uniform_filter(total, smoothing_cells, mode="nearest")
        count = ndimage.uniform_filter(count, smoothing_cells, mode="nearest")
    has = count > 1e-9
    grid = np.where(has, total / np.where(has, count, 1.0), np.nan)
    dtm = (fill_voids(grid, linear_fill) + offset).astype(np.float32)
    return Raster(dtm, transform, crs_wkt, DTM_NODATA)


def fill_voids(grid: np.ndarray, linear: bool = True) -> np.ndarray:
    """NaN cells filled by linear interpolation between the cells around each void, nearest
    value outside their hull. Only void borders are triangulated, so it stays fast on big grids.
    linear=False: nearest value everywhere (a fast fill for intermediate surfaces)."""
    grid = np.asarray(grid, dtype=np.float64)
    void = ~np.isfinite(grid)
    if not void.any():
        return grid
    if void.all():
        raise RoofReconError("No cell of the grid has a value: nothing to interpolate from")
    if not linear:
        _, (row, col) = ndimage.distance_transform_edt(void, return_indices=True)
        return grid[row, col]
    border = ~void & ndimage.binary_dilation(void, structure=np.ones((3, 3), bool))
    src = np.argwhere(border).astype(np.float64)
    values = grid[border]
    dst = np.argwhere(void).astype(np.float64)
    filled = np.full(len(dst), np.nan)
    if len(src) >= 3:
        from scipy.interpolate import LinearNDInterpolator
        from scipy.spatial import QhullError

        try:
            with one_blas_thread():   # the interpolator's one LU per triangle
                filled = LinearNDInterpolator(src, values)(dst)
        except QhullError:  # all border cells on one line: nearest only
            pass
    missing = ~np.isfinite(filled)
    if missing.any():
        _, nearest = cKDTree(src).query(dst[missing])
        filled[missing] = values[nearest]
    out = grid.copy()
    out[void] = filled
    return out
