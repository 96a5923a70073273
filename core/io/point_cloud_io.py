"""Reading LAS/LAZ, PLY and XYZ/CSV point clouds and writing LAS/LAZ with stage dimensions and CRS."""
from __future__ import annotations

import os
from typing import Optional

import numpy as np

from ..errors import RoofReconError
from .files import atomic_output
from ..point_cloud import STAGE_DIMENSIONS, PointCloud

POINT_CLOUD_EXTENSIONS = (".las", ".laz", ".ply", ".xyz", ".txt", ".csv")
# Stray points: the dense core is the set of coarse cells holding at least this share of the points of the
# cell of the median point; points farther than the margin outside the core's extent are outliers (a point at (0, 0) or
# 20 km away makes a DTM of millions of cells). More outliers than the share refused means a broken file.
OUTLIER_CELL_M = 20.0
DENSE_CELL_SHARE = 0.05
OUTLIER_MARGIN_M = 50.0
MAX_OUTLIER_SHARE = 0.5
# A tile wider than this (after stray points are dropped) needs rasters of billions of cells: refused.
MAX_TILE_SPAN_M = 10_000.0


def read_point_cloud(path: str, crs_wkt: Optional[str] = None, require_crs: bool = False) -> PointCloud:
    """Read a point cloud file; `crs_wkt` overrides the file's CRS (or supplies a missing one)."""
    if not os.path.isfile(path):
        raise RoofReconError(f"Point cloud file not found: {path}")
    if os.path.getsize(path) == 0:
        raise RoofReconError(f"Point cloud file is empty: {path}")
    ext = os.path.splitext(path)[1].lower()
    if ext in (".las", ".laz"):
        cloud = _read_las(path)
    elif ext == ".ply":
        cloud = _read_ply(path)
    elif ext in (".xyz", ".txt", ".csv"):
        cloud = _read_text(path)
    else:
        raise RoofReconError(f"Unsupported point cloud format '{ext}' for {path}; "
                             f"use one of {', '.join(POINT_CLOUD_EXTENSIONS)}")
    if crs_wkt:
        cloud.crs_wkt = crs_wkt
    if len(cloud) == 0:
        raise RoofReconError(f"Point cloud has no points: {path}")
    bad = ~np.isfinite(cloud.xyz).all(axis=1)
    if bad.any():
        raise RoofReconError(f"Point cloud {path} has {int(bad.sum())} points with NaN or infinite coordinates")
    if require_crs and not cloud.crs_wkt:
        raise RoofReconError(f"Point cloud {path} has no CRS in its header; give the CRS explicitly")
    return cloud


def outlying_points(xy: np.ndarray, cell_m: float = OUTLIER_CELL_M, margin_m: float = OUTLIER_MARGIN_M,
                    dense_share: float = DENSE_CELL_SHARE) -> np.ndarray:
    """Points far outside the extent of the cloud's dense core (a coarse occupancy grid), as a boolean mask."""
    xy = np.asarray(xy, dtype=np.float64)[:, :2]
    if len(xy) == 0:
        return np.zeros(0, bool)
    cells = np.floor((xy - xy.min(axis=0)) / cell_m).astype(np.int64)
    rows = int(cells[:, 1].max()) + 1          # one int64 key per cell: unique on rows of a 2-column array sorts 8x slower
    keys, inverse, counts = np.unique(cells[:, 0] * rows + cells[:, 1], return_inverse=True, return_counts=True)
    occupied = np.column_stack([keys // rows, keys % rows])
    # The median over points, not cells: a thousand stray points in a thousand cells outvote no core cell.
    dense = counts >= dense_share * np.median(counts[inverse.reshape(-1)])
    margin = int(np.ceil(margin_m / cell_m))
    low, high = occupied[dense].min(axis=0) - margin, occupied[dense].max(axis=0) + margin
    return ((cells < low) | (cells > high)).any(axis=1)


def drop_outlying_points(cloud: PointCloud, source: str) -> "tuple[PointCloud, int]":
    """The cloud without its outlying points and how many were dropped; refuses a cloud of mostly outliers."""
    far = outlying_points(cloud.xyz)
    n = int(np.count_nonzero(far))
    if n == 0:
        return cloud, 0
    if n > MAX_OUTLIER_SHARE * len(cloud):
        raise RoofReconError(f"{source}: {n} of {len(cloud)} points lie far from the rest (no dense core of "
                             f"points); check the coordinates")
    return cloud.subset(np.flatnonzero(~far)), n


def check_tile_span(cloud: PointCloud, source: str, max_span_m: float = MAX_TILE_SPAN_M) -> None:
    """Refuse a cloud wider than a tile can be (its DTM and grids would not fit in memory)."""
    span = cloud.xyz[:, :2].max(axis=0) - cloud.xyz[:, :2].min(axis=0)
    if (span > max_span_m).any():
        raise RoofReconError(f"{source} spans {span[0]:.0f} x {span[1]:.0f} m, more than a tile of "
                             f"{max_span_m:.0f} m; split it into tiles (or check the coordinates)")


def _stage_dimension(path: str, name: str, values: np.ndarray) -> np.ndarray:
    """A stage dimension (cluster_id, roof_shape, ...) in its own type, or an error when the file's dimension
    of that name holds something else (another tool's arrays, fractions where ids belong)."""
    dtype = np.dtype(STAGE_DIMENSIONS[name][0])
    problem = None
    if values.ndim != 1:
        problem = f"an array of {values.shape[1:]} values per point"
    elif dtype.kind in "iu":
        with np.errstate(invalid="ignore", over="ignore"):
            cast = values.astype(dtype)
            if not np.array_equal(cast.astype(np.float64), values.astype(np.float64)):
                problem = f"{values.dtype} values that are not {dtype} numbers"
    elif values.dtype.kind not in "iuf" or not np.isfinite(values.astype(np.float64)).all():
        problem = f"{values.dtype} values that are not finite numbers"
    if problem:
        raise RoofReconError(f"LAS/LAZ file {path} has an extra dimension '{name}' holding {problem}, not the "
                             f"{dtype} RoofRecon writes: rename or remove that dimension of the other tool")
    return values.astype(dtype)


def _read_las(path: str) -> PointCloud:
    import laspy

    try:
        las = laspy.read(path)
    except Exception as exc:  # laspy raises many kinds for truncated or foreign files
        raise RoofReconError(f"Cannot read LAS/LAZ file {path}: {exc}") from exc
    try:
        xyz = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)]).astype(np.float64)
    except Exception as exc:
        raise RoofReconError(f"LAS/LAZ file {path} is truncated or corrupt: {exc}") from exc
    dims = set(las.point_format.dimension_names)
    rgb = None
    if {"red", "green", "blue"} <= dims:
        raw = np.column_stack([las.red, las.green, las.blue]).astype(np.float32)
        if raw.max(initial=0) > 0:  # formats with colour fields but no colour store zeros
            rgb = raw / (255.0 if raw.max() <= 255 else 65535.0)
    synthetic = np.asarray(las.synthetic, dtype=bool) if "synthetic" in dims else None
    extra = {name: np.asarray(las[name]) for name in las.point_format.extra_dimension_names}
    for name in set(extra) & set(STAGE_DIMENSIONS):
        extra[name] = _stage_dimension(path, name, extra[name])
    return PointCloud(xyz, rgb, np.asarray(las.classification, dtype=np.uint8), synthetic, extra,
                      _las_crs_wkt(las.header))


def las_crs_wkt(path: str) -> Optional[str]:
    """The CRS in a LAS/LAZ header, read without the points (None: the header has none)."""
    import laspy

    with laspy.open(path) as reader:
        return _las_crs_wkt(reader.header)


def _las_crs_wkt(header) -> Optional[str]:
    """CRS from the WKT VLR, else from the GeoTIFF keys' EPSG code."""
    from laspy.vlrs.known import GeoKeyDirectoryVlr, WktCoordinateSystemVlr

    for vlr in list(header.vlrs) + list(getattr(header, "evlrs", None) or []):
        if isinstance(vlr, WktCoordinateSystemVlr) and vlr.string.strip("\x00 "):
            return vlr.string.strip("\x00 ")
    for vlr in header.vlrs:
        if isinstance(vlr, GeoKeyDirectoryVlr):
            for key in vlr.geo_keys:
                # 3072 ProjectedCSTypeGeoKey, 2048 GeographicTypeGeoKey; 32767 means user-defined
                if key.id in (3072, 2048) and 0 < key.value_offset < 32767:
                    return _epsg_wkt(key.value_offset)
    return None


def _epsg_wkt(code: int) -> Optional[str]:
    from rasterio.crs import CRS
    try:
        return CRS.from_epsg(int(code)).to_wkt()
    except Exception:
        return None


def _read_ply(path: str) -> PointCloud:
    import open3d as o3d

    _check_ply_length(path)
    pcd = o3d.io.read_point_cloud(path, format="ply")
    xyz = np.asarray(pcd.points, dtype=np.float64)
    if len(xyz) == 0:
        raise RoofReconError(f"PLY file {path} has no readable vertices")
    rgb = np.asarray(pcd.colors, dtype=np.float32) if pcd.has_colors() else None
    return PointCloud(xyz, rgb)


_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}


def _check_ply_length(path: str) -> None:
    """Refuse a PLY file shorter than its header says: Open3D reads the missing vertices as zeros
    (or garbage) with only a warning."""
    with open(path, "rb") as f:
        if f.read(3) != b"ply":
            raise RoofReconError(f"Not a PLY file: {path}")
        f.seek(0)
        header = []
        for line in f:
            header.append(line.decode("ascii", "replace").strip())
            if header[-1] == "end_header" or len(header) > 1000:
                break
        body_start = f.tell() if header[-1] == "end_header" else None
    if body_start is None:
        raise RoofReconError(f"PLY file {path} has no end_header line: truncated or not a PLY file")
    binary = any(line.startswith("format binary") for line in header)
    elements = []  # [name, count, row bytes or None when a list property makes rows variable]
    for words in (line.split() for line in header):
        if words[:1] == ["element"] and len(words) == 3 and words[2].isdigit():
            elements.append([words[1], int(words[2]), 0])
        elif words[:1] == ["property"] and elements and elements[-1][2] is not None:
            item = _PLY_SIZES.get(words[1]) if len(words) == 3 else None  # a list property has 5 words
            elements[-1][2] = None if item is None else elements[-1][2] + item
    rows = [e for e in elements if e[0] == "vertex"]
    if not rows:
        raise RoofReconError(f"PLY file {path} has no vertex element")
    size = os.path.getsize(path) - body_start
    # Only the elements up to the vertices are counted: faces after them have variable-length rows.
    before = elements[: elements.index(rows[0]) + 1]
    if binary:
        if all(e[2] for e in before):
            need = sum(count * row for _, count, row in before)
            if size < need:
                raise RoofReconError(f"PLY file {path} is truncated: its header declares {rows[0][1]} vertices "
                                     f"({need} bytes) but it holds {size} bytes after the header")
        return
    with open(path, "rb") as f:
        f.seek(body_start)
        lines = sum(1 for line in f if line.strip())
    need = sum(count for _, count, _ in before)
    if lines < need:
        raise RoofReconError(f"PLY file {path} is truncated: its header declares {rows[0][1]} vertices but "
                             f"it holds {lines} data lines")


_TEXT_COLUMNS = {
    "x": "x", "y": "y", "z": "z", "r": "r", "red": "r", "g": "g", "green": "g", "b": "b", "blue": "b",
    "classification": "c", "class": "c",
}


def _read_text(path: str) -> PointCloud:
    """x y z [r g b] text, whitespace or comma separated, with an optional header line naming columns."""
    with open(path, "r", errors="replace") as f:
        first = f.readline()
    delimiter = "," if "," in first else None
    tokens = [t.strip().lower() for t in (first.split(",") if delimiter else first.split())]
    has_header = bool(tokens) and not _is_number(tokens[0])
    try:
        data = np.loadtxt(path, delimiter=delimiter, skiprows=1 if has_header else 0, ndmin=2,
                          dtype=np.float64)
    except ValueError as exc:
        raise RoofReconError(f"Cannot parse text point cloud {path}: {exc}") from exc
    if data.shape[1] < 3:
        raise RoofReconError(f"Text point cloud {path} needs at least x, y, z columns")
    if has_header:
        names = [_TEXT_COLUMNS.get(t, t) for t in tokens]
        col = {n: i for i, n in enumerate(names)}
        if not {"x", "y", "z"} <= set(col):
            raise RoofReconError(f"Header of {path} must name x, y and z columns, found {tokens}")
    else:
        col = {"x": 0, "y": 1, "z": 2}
        if data.shape[1] >= 6:
            col.update(r=3, g=4, b=5)
    xyz = data[:, [col["x"], col["y"], col["z"]]]
    rgb = None
    if {"r", "g", "b"} <= set(col):
        raw = data[:, [col["r"], col["g"], col["b"]]].astype(np.float32)
        peak = raw.max(initial=0)
        rgb = raw if peak <= 1.0 else raw / (255.0 if peak <= 255 else 65535.0)
    cls = data[:, col["c"]].astype(np.uint8) if "c" in col else None
    return PointCloud(xyz, rgb, cls)


def _is_number(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


def write_point_cloud(path: str, cloud: PointCloud, scale_m: float = 0.001) -> str:
    """Write LAS 1.4 (LAZ when the name ends in .laz) with RGB, synthetic flags, extra dims and CRS."""
    import laspy
    from laspy.vlrs.known import WktCoordinateSystemVlr

    ext = os.path.splitext(path)[1].lower()
    if ext not in (".las", ".laz"):
        raise RoofReconError(f"Point clouds are written as .las or .laz, not '{ext}': {path}")
    xyz = cloud.xyz
    if len(xyz) and not np.isfinite(xyz).all():
        raise RoofReconError("Cannot write points with NaN or infinite coordinates")
    header = laspy.LasHeader(point_format=7 if cloud.has_rgb else 6, version="1.4")
    low = np.floor(xyz.min(axis=0)) if len(xyz) else np.zeros(3)
    span = xyz.max(axis=0) - low if len(xyz) else np.zeros(3)
    header.offsets = low
    # LAS stores int32 steps: a span beyond 2**31 steps (a stray point 3000 km off) gets a coarser decimal step
    coarsest = 10.0 ** np.ceil(np.log10(np.maximum(span, 1e-9) / (2**31 - 2)))
    header.scales = np.maximum(scale_m, coarsest)
    for name, values in cloud.extra.items():
        header.add_extra_dim(laspy.ExtraBytesParams(name=name, type=_las_type(name, values)))
    if cloud.crs_wkt:
        header.vlrs.append(WktCoordinateSystemVlr(cloud.crs_wkt))
        header.global_encoding.wkt = True
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.classification = cloud.classification
    las.synthetic = cloud.synthetic.astype(np.uint8)
    if cloud.has_rgb:
        rgb16 = np.round(np.clip(cloud.rgb, 0, 1) * 65535).astype(np.uint16)
        las.red, las.green, las.blue = rgb16[:, 0], rgb16[:, 1], rgb16[:, 2]
    for name, values in cloud.extra.items():
        las[name] = values.astype(_las_type(name, values))
    with atomic_output(path) as tmp:
        try:
            las.write(tmp)
        except Exception as exc:
            raise RoofReconError(f"Cannot write {path}: {exc}") from exc
    return path


def _las_type(name: str, values: np.ndarray):
    if name in STAGE_DIMENSIONS:
        return np.dtype(STAGE_DIMENSIONS[name][0])
    dtype = np.asarray(values).dtype
    if dtype == bool:
        return np.dtype(np.uint8)
    if dtype == np.float16:
        return np.dtype(np.float32)
    return dtype
