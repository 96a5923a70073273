"""Georeferenced rasters (DTM, DSM, building masks) and their GeoTIFF I/O."""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
from affine import Affine

from .errors import RoofReconError
from .io.files import atomic_output


@dataclass
class Raster:
    array: np.ndarray            # (rows, cols); row 0 is the north edge
    transform: Affine            # pixel (col, row) -> map (x, y), rasterio convention
    crs_wkt: Optional[str] = None
    nodata: Optional[float] = None

    @property
    def shape(self) -> Tuple[int, int]:
        return self.array.shape

    @property
    def cell_size(self) -> float:
        return float(abs(self.transform.a))

    @property
    def bounds(self) -> Tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) in map units."""
        rows, cols = self.array.shape
        x0, y0 = self.transform * (0, 0)
        x1, y1 = self.transform * (cols, rows)
        return min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)

    def valid(self) -> np.ndarray:
        """Boolean grid of cells holding data."""
        return self.holds_data(self.array)

    def holds_data(self, values: np.ndarray) -> np.ndarray:
        """Whether values of this raster (the grid or cells taken from it) hold data."""
        ok = np.isfinite(values) if np.issubdtype(values.dtype, np.floating) else np.ones(values.shape, bool)
        if self.nodata is not None and not (isinstance(self.nodata, float) and np.isnan(self.nodata)):
            ok &= values != self.nodata
        return ok

    def cell_index(self, xy: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) of the cell under each map point."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        inv = ~self.transform
        col = np.floor(inv.a * xy[:, 0] + inv.b * xy[:, 1] + inv.c).astype(np.int64)
        row = np.floor(inv.d * xy[:, 0] + inv.e * xy[:, 1] + inv.f).astype(np.int64)
        rows, cols = self.array.shape
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        return np.clip(row, 0, rows - 1), np.clip(col, 0, cols - 1), inside

    def set_at(self, xy: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(set, inside) per map point: on a valid cell whose value is > 0 (a mask), and on the grid."""
        row, col, inside = self.cell_index(xy)
        values = self.array[row, col]
        with np.errstate(invalid="ignore"):
            return inside & self.holds_data(values) & (values > 0), inside

    def sample(self, xy: np.ndarray, outside: float = np.nan) -> np.ndarray:
        """Value of the cell under each point (float64); `outside` off the grid or on nodata."""
        row, col, inside = self.cell_index(xy)
        cells = self.array[row, col]
        values = cells.astype(np.float64)
        # Only the sampled cells are checked: one building's outline samples a tile's DTM.
        ok = inside & self.holds_data(cells)
        values[~ok] = outside
        return values

    def sample_bilinear(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of a float grid at map points (nearest at the edges)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        inv = ~self.transform
        fc = inv.a * xy[:, 0] + inv.b * xy[:, 1] + inv.c - 0.5
        fr = inv.d * xy[:, 0] + inv.e * xy[:, 1] + inv.f - 0.5
        rows, cols = self.array.shape
        np.clip(fc, 0, cols - 1, out=fc)
        np.clip(fr, 0, rows - 1, out=fr)
        c0 = np.minimum(np.floor(fc).astype(np.int64), max(cols - 2, 0))
        r0 = np.minimum(np.floor(fr).astype(np.int64), max(rows - 2, 0))
        tc = fc - c0
        tr = fr - r0
        # The four corners by flat index (take is several times quicker than a[r, c] on millions of
        # points); the next column and row are one step on, none on a grid one cell wide or high.
        a = self.array.astype(np.float64).ravel()
        corner = r0 * cols + c0
        right, down = min(cols - 1, 1), min(rows - 1, 1) * cols
        left_share = 1 - tc
        top = a.take(corner) * left_share + a.take(corner + right) * tc
        bottom = a.take(corner + down) * left_share + a.take(corner + down + right) * tc
        return top * (1 - tr) + bottom * tr

    def cell_centers(self) -> Tuple[np.ndarray, np.ndarray]:
        """Map x and y of every cell centre, as two (rows, cols) grids."""
        rows, cols = self.array.shape
        c, r = np.meshgrid(np.arange(cols) + 0.5, np.arange(rows) + 0.5)
        t = self.transform
        return t.a * c + t.b * r + t.c, t.d * c + t.e * r + t.f


def grid_for_bounds(xmin: float, ymin: float, xmax: float, ymax: float,
                    cell_size_m: float) -> Tuple[Affine, Tuple[int, int]]:
    """North-up transform and (rows, cols) of a grid covering the bounds, snapped to the cell size."""
    if not cell_size_m > 0:
        raise RoofReconError(f"Cell size must be positive, got {cell_size_m}")
    x0 = np.floor(xmin / cell_size_m) * cell_size_m
    y1 = np.ceil(ymax / cell_size_m) * cell_size_m
    cols = max(int(np.ceil((xmax - x0) / cell_size_m)), 1)
    rows = max(int(np.ceil((y1 - ymin) / cell_size_m)), 1)
    if xmax >= x0 + cols * cell_size_m:
        cols += 1
    if ymin <= y1 - rows * cell_size_m:
        rows += 1
    return Affine(cell_size_m, 0.0, x0, 0.0, -cell_size_m, y1), (rows, cols)


def read_raster(path: str, band: int = 1) -> Raster:
    """One band of a GeoTIFF (or any GDAL raster) with its transform, CRS and nodata."""
    import rasterio
    from rasterio.errors import RasterioIOError

    if not os.path.exists(path):
        raise RoofReconError(f"Raster file not found: {path}")
    try:
        with rasterio.open(path) as src:
            array = src.read(band)
            crs = src.crs.to_wkt() if src.crs else None
            return Raster(array, src.transform, crs, src.nodata)
    except (RasterioIOError, IndexError, ValueError) as exc:
        raise RoofReconError(f"Cannot read raster {path}: {exc}") from exc


def write_raster(path: str, raster: Raster, compress: str = "deflate") -> str:
    """Write a single-band GeoTIFF atomically (no half-written file on failure)."""
    import rasterio

    array = raster.array
    if array.dtype == bool:
        array = array.astype(np.uint8)
    rows, cols = array.shape
    profile = dict(driver="GTiff", width=cols, height=rows, count=1, dtype=array.dtype.name,
                   transform=raster.transform, compress=compress)
    if raster.crs_wkt:
        profile["crs"] = rasterio.crs.CRS.from_wkt(raster.crs_wkt)
    if raster.nodata is not None:
        profile["nodata"] = raster.nodata
    if rows >= 256 and cols >= 256:
        profile.update(tiled=True, blockxsize=256, blockysize=256)
    with atomic_output(path) as tmp:
        with rasterio.open(tmp, "w", **profile) as dst:
            dst.write(array, 1)
    return path
