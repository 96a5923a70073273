"""Building points: points inside the building mask and above the DTM, split into buildings by
Euclidean cluster extraction (the paper's step 1, PCL's algorithm; Danesfield: 2 m, 100 to 600,000
points), and, when no mask is given, the mask itself derived from the points as Danesfield's height
segmentation did (2 m for the mask, 4 m for seeds, vegetation removed by scatter and colour).
"""
from __future__ import annotations

from typing import Dict, List, Optional

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from shapely.geometry import MultiPoint

from ..alpha_shape import alpha_shape, default_alpha_m, point_spacing_m
from ..errors import RoofReconError
from ..neighbourhood import height_scatter, local_roughness
from ..point_cloud import PointCloud
from ..progress import NO_PROGRESS, Progress
from ..raster import Raster, grid_for_bounds

CLUSTER_TILE_POINTS = 250_000  # points per clustering tile: bounds the pair list to a few 100 MB
GREEN_LIMIT_FACTOR = 0.8       # roughness limit of green cells, times max_roughness_m
OTHER_LIMIT_FACTOR = 1.35      # ... of other cells when colour exists (stereo roofs can be rough)
# A roof edge lies within ~1 m of the roof beside it (the eave of a 45 degree roof 1 m in) plus
# stereo noise; walls and the ground that matching smears up to the eaves lie lower.
EDGE_MAX_DROP_M = 2.0
EDGE_ROOF_NEIGHBOURS = 8       # clustered points whose median z is "the roof beside" a candidate
MIN_TILE_TOLERANCES = 4.0      # a clustering tile is at least this many cluster tolerances wide
# Automatic roughness limit (Otsu between roof and foliage roughness): within these bounds, the
# upper one when too few points; lidar roofs are ~0.02 m rough, stereo roofs ~0.2 m.
ROUGHNESS_LIMIT_M = (0.08, 0.45)
MIN_ROUGHNESS_POINTS = 10
ROUGHNESS_TOP_PERCENTILE = 99.0  # the histogram ends here: a few very rough points do not stretch it
ROUGHNESS_BINS = 256
# Otsu's split needs two modes: with one building and scarce foliage it falls inside the roof mode
# (a 40 m one-building scene at 0.3 m noise: split 0.25 m, roof median 0.24 m, 62 % of the roof
# kept). Raising the split for the whole cloud lets foliage in where it is plentiful (its roofs and
# crowns overlap: median + 2.5 robust sigmas of the lower mode took 7,700 more tree points on a 200 m
# legacy scene), so the roof mode is measured per region of dense high cells instead, where a
# building alone is one population. A region is one roof when its points' roughness is smoother
# than the split as a whole (median) and its upper half narrow: a roof is one surface at one noise
# level, and foliage attached to it widens the upper half of its roughness.
NORMAL_QUARTILE_Z = 0.6745       # a normal population's quartiles lie this many sigmas from its median
ROOF_MAX_RELATIVE_SPREAD = 0.33  # sigma / median of the upper half of one roof's roughness (sigma from
                                 # the upper quartile): 0.17-0.32 for the buildings alone of 20
                                 # one-building synthetic scenes at 0.3 m noise (0.37-0.60 for four
                                 # with Otsu's split at 0.38 m or more), 0.35-0.94 with crowns
                                 # attached but 0.27 and 0.32 for two where they are 7 and 15 % of
                                 # the points: those may come in (benchmarks/bench_derived_mask.py)
ROOF_TAIL_SIGMAS = 2.0           # a roof's cells may be as rough as its median + 2 sigmas (sigma from the
                                 # lower quartile, which attached foliage does not widen)
FOLIAGE_FLOOR_PERCENTILE = 10.0  # ... but no rougher than the smoothest tenth of the cloud's foliage
                                 # (the points of regions rougher than the split as a whole and not
                                 # roofs): where foliage exists the raise stays below it, where none
                                 # does only ROUGHNESS_LIMIT_M bounds it
# Without colour, a second cue tells crowns from a rough roof: height_scatter, which a 3D
# neighbourhood hides (at 0.3 m roof noise, regions' median 3D roughness 0.34-0.44 m for crowns,
# 0.19-0.34 m for roofs; height scatter 0.74-0.87 m against 0.28-0.44 m). Otsu's split of it marks
# foliage-like points; a region mostly without them is judged on its other points (crowns attached
# no longer widen its roughness), and is a roof even where Otsu's roughness split falls below its
# median (one building and no trees: the split halves the roof's own mode).
ROOF_MAX_FOLIAGE_SHARE = 0.5     # share of foliage-like points (by height scatter) below which a region
                                 # is mostly roof: roofs alone 0.11-0.38 (noisier patches, edges,
                                 # ridges) but one rough roof 0.61, crowns 0.64-0.92, roof and
                                 # crowns 0.37-0.55 (benchmarks/bench_derived_mask.py scenes)
SCATTER_NEIGHBOURS = 24          # neighbours in plan of height_scatter: the roughness's k


def height_above_dtm(xyz: np.ndarray, dtm: Raster) -> np.ndarray:
    """z minus the DTM at each point (bilinear); NaN off the DTM."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    height = xyz[:, 2] - dtm.sample_bilinear(xyz[:, :2])
    _, _, inside = dtm.cell_index(xyz[:, :2])
    height[~inside] = np.nan
    return height


def same_crs(a: Optional[str], b: Optional[str]) -> bool:
    """True when either CRS is unknown or both describe the same system."""
    if not a or not b or a == b:
        return True
    from pyproj import CRS

    try:
        return CRS.from_wkt(a).equals(CRS.from_wkt(b), ignore_axis_order=True)
    except Exception:  # an unreadable WKT: be strict rather than silently wrong
        return False


def building_points(xyz: np.ndarray, dtm: Raster, mask: Optional[Raster], min_height_m: float = 2.0,
                    crs_wkt: Optional[str] = None, progress: Progress = NO_PROGRESS,
                    height: Optional[np.ndarray] = None) -> np.ndarray:
    """Bool (N,): inside the mask (any value > 0, sampled through its geotransform) and at least
    `min_height_m` above the DTM. Without a mask, height alone decides. `height`: height_above_dtm
    of xyz when the caller has it already."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    for raster, what in ((dtm, "DTM"), (mask, "building mask")):
        if raster is not None and not same_crs(crs_wkt, raster.crs_wkt):
            raise RoofReconError(f"The {what} is in another CRS than the points; reproject it to the "
                                 f"points' CRS first")
    if len(xyz) == 0:
        return np.zeros(0, bool)
    with np.errstate(invalid="ignore"):
        selected = (height_above_dtm(xyz, dtm) if height is None else height) >= min_height_m
    if mask is not None:
        in_mask, inside = mask.set_at(xyz[:, :2])
        if not inside.any():
            raise RoofReconError(f"The building mask (extent {_extent(mask.bounds)}) does not overlap the "
                                 f"point cloud (extent {_extent(_xy_bounds(xyz))})")
        selected &= in_mask
    if not selected.any():
        progress.info(f"No point is inside the building mask and {min_height_m:g} m above the DTM: "
                      f"no building points")
    return selected


def _xy_bounds(xyz):
    return (*xyz[:, :2].min(axis=0), *xyz[:, :2].max(axis=0))


def _extent(b) -> str:
    return f"{b[0]:.1f}, {b[1]:.1f} - {b[2]:.1f}, {b[3]:.1f}"


def euclidean_clusters(xyz: np.ndarray, tolerance_m: float = 2.0, min_points: int = 100,
                       max_points: int = 600_000, progress: Progress = NO_PROGRESS) -> np.ndarray:
    """Int32 cluster id per point (-1: in no cluster of min_points..max_points points): connected
    components of the graph linking points closer than tolerance_m. Ids go by decreasing size.

    Exact and bounded in memory: the cloud is cut into tiles with a tolerance-wide halo, so every
    linked pair lies whole in some tile; each tile's components are joined through shared points."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    n = len(xyz)
    labels = np.full(n, -1, np.int32)
    if n == 0:
        return labels
    if not tolerance_m > 0:
        raise RoofReconError(f"Cluster tolerance must be positive, got {tolerance_m}")
    local = xyz - xyz.min(axis=0)
    extent = np.maximum(local[:, :2].max(axis=0), tolerance_m)
    side = max(np.sqrt(extent.prod() * CLUSTER_TILE_POINTS / n), MIN_TILE_TOLERANCES * tolerance_m)
    n_tiles = np.maximum(np.ceil(extent / side).astype(int), 1)
    sources, targets = [], []
    total, done = int(n_tiles.prod()), 0
    for i in range(n_tiles[0]):
        for j in range(n_tiles[1]):
            lo = np.array([i, j]) * side - tolerance_m
            hi = lo + side + 2.0 * tolerance_m
            ext = np.flatnonzero(np.all((local[:, :2] >= lo) & (local[:, :2] < hi), axis=1))
            if len(ext) > 1:
                pairs = cKDTree(local[ext]).query_pairs(tolerance_m, output_type="ndarray")
                m = len(ext)
                graph = coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
                _, tile_label = connected_components(graph, directed=False)
                first = np.full(tile_label.max() + 1, m, np.int64)
                np.minimum.at(first, tile_label, np.arange(m))
                sources.append(ext)
                targets.append(ext[first[tile_label]])
            done += 1
            progress.update(done / total)
    if sources:
        src = np.concatenate(sources)
        dst = np.concatenate(targets)
        graph = coo_matrix((np.ones(len(src), np.int8), (src, dst)), shape=(n, n))
        _, component = connected_components(graph, directed=False)
    else:
        component = np.arange(n)
    size = np.bincount(component)
    keep = (size >= min_points) & (size <= max_points)
    kept = np.flatnonzero(keep)
    order = kept[np.argsort(-size[kept], kind="stable")]
    new_id = np.full(len(size), -1, np.int32)
    new_id[order] = np.arange(len(order), dtype=np.int32)
    return new_id[component]


def grow_beyond_mask(cloud: PointCloud, height: np.ndarray, cluster_id: np.ndarray, min_height_m: float = 2.0,
                     step_m: float = 1.0, max_m: float = 2.0, max_roughness_m: Optional[float] = None,
                     min_excess_green: float = 0.15, max_drop_m: Optional[float] = EDGE_MAX_DROP_M,
                     surface: Optional[tuple] = None, roughness_split_m: Optional[float] = None) -> np.ndarray:
    """cluster_id with the building points a shifted or eroded mask missed: points at least
    min_height_m above the DTM (`height`), smooth (with RGB the limit is OTHER_LIMIT_FACTOR looser)
    and not green (see derive_building_mask), and no more than max_drop_m below the roof beside them
    (median z of the nearest clustered points; None: no such test) join the cluster of the nearest
    clustered point within step_m, ring by ring, at most max_m beyond it. Roof edges are what masks
    miss most; trees beside them stay out by roughness and colour, walls and ground smeared up by
    stereo matching by their height."""
    ids = np.asarray(cluster_id, np.int32).copy()
    clustered = np.flatnonzero(ids >= 0)
    if not (step_m > 0 and max_m > 0) or len(clustered) == 0:
        return ids
    with np.errstate(invalid="ignore"):
        high = np.flatnonzero((ids < 0) & (height >= min_height_m))
    if len(high) == 0:
        return ids
    dist, _ = cKDTree(cloud.xyz[clustered, :2]).query(cloud.xyz[high, :2], distance_upper_bound=max_m + 1e-6)
    near = high[np.isfinite(dist)]
    if len(near) == 0:
        return ids
    # Roughness of the clustered points and the candidates (from `surface`, among all high points, or
    # among these points alone): the limit comes from the roofs and the edges beside them.
    pool = np.concatenate([clustered, near])
    roughness, green = surface_at(cloud, pool, surface)
    limit = roughness_split(roughness, roughness_split_m) if max_roughness_m is None else max_roughness_m
    if cloud.rgb is not None and max_roughness_m is None:
        limit *= OTHER_LIMIT_FACTOR  # colour keeps trees out surer than roughness (as in derive_building_mask)
    ok = (roughness[len(clustered):] <= limit) & (green[len(clustered):] <= min_excess_green)
    if max_drop_m is not None:
        dist, j = cKDTree(cloud.xyz[clustered, :2]).query(cloud.xyz[near, :2], k=EDGE_ROOF_NEIGHBOURS,
                                                           distance_upper_bound=max_m + 1e-6)
        roof_z = np.where(np.isfinite(dist), cloud.xyz[clustered[np.minimum(j, len(clustered) - 1)], 2], np.nan)
        with np.errstate(invalid="ignore"):  # every row has its nearest neighbour: no all-NaN median
            ok &= cloud.xyz[near, 2] >= np.nanmedian(roof_z, axis=1) - max_drop_m
    candidates = near[ok]
    frontier = clustered
    # Ring by ring until nothing joins (the pool already ends max_m out); the cap only bounds the loop.
    for _ in range(int(np.ceil(max_m / step_m)) * 4 + 4):  # loop over rings, vectorised inside
        if len(candidates) == 0 or len(frontier) == 0:
            break
        d, j = cKDTree(cloud.xyz[frontier]).query(cloud.xyz[candidates], distance_upper_bound=step_m + 1e-6)
        joined = np.isfinite(d)
        ids[candidates[joined]] = ids[frontier[j[joined]]]
        frontier, candidates = candidates[joined], candidates[~joined]
    return ids


def roughness_and_green(cloud: PointCloud, k: int = 24) -> tuple:
    """Per point: roughness (RMS off the plane of its k neighbours, metres) and excess green
    2g - r - b (zeros without RGB): foliage is rough, and green where colour exists."""
    if len(cloud) == 0:
        return np.zeros(0), np.zeros(0)
    roughness = local_roughness(cloud.xyz, k)
    if cloud.rgb is None:
        return roughness, np.zeros(len(cloud))
    r, g, b = cloud.rgb[:, 0], cloud.rgb[:, 1], cloud.rgb[:, 2]
    return roughness, 2.0 * g - r - b


def surface_at(cloud: PointCloud, index: np.ndarray, surface: Optional[tuple] = None) -> tuple:
    """roughness_and_green of the points `index`: among themselves, or looked up in `surface`
    ((N,) roughness and excess green of the whole cloud, made once by high_points_surface)."""
    if surface is None:
        return roughness_and_green(cloud.subset(index))
    return surface[0][index], surface[1][index]


def high_points_surface(cloud: PointCloud, high: np.ndarray) -> tuple:
    """(N,) roughness and excess green of the points where `high` (NaN and 0 elsewhere), computed
    among the high points once for every stage-3 test that judges them."""
    roughness, green = np.full(len(cloud), np.nan), np.zeros(len(cloud))
    index = np.flatnonzero(high)
    roughness[index], green[index] = roughness_and_green(cloud.subset(index))
    return roughness, green


def roughness_split(roughness: np.ndarray, fixed_m: Optional[float] = None) -> float:
    """The roughness between roofs and foliage: `fixed_m` when given (the tiles of a mosaic share one,
    so that a building does not change with the tile it is seen from), else this cloud's own."""
    return auto_roughness_limit_m(roughness) if fixed_m is None else float(fixed_m)


def auto_roughness_limit_m(roughness: np.ndarray) -> float:
    """Roughness between the cloud's roof and foliage modes (Otsu's threshold on the points above
    the mask height), within ROUGHNESS_LIMIT_M."""
    r = roughness[np.isfinite(roughness)]
    if len(r) < MIN_ROUGHNESS_POINTS:
        return ROUGHNESS_LIMIT_M[1]
    return float(np.clip(otsu_threshold(r), *ROUGHNESS_LIMIT_M))


def otsu_threshold(values: np.ndarray) -> float:
    """Otsu's threshold between two modes of finite `values` (the histogram ends at their
    ROUGHNESS_TOP_PERCENTILE: a few far values do not stretch it)."""
    r = values[np.isfinite(values)]
    top = max(float(np.percentile(r, ROUGHNESS_TOP_PERCENTILE)), 1e-6)
    counts, edges = np.histogram(np.clip(r, 0.0, top), ROUGHNESS_BINS, (0.0, top))
    centre = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(counts)
    w1 = w0[-1] - w0
    s0 = np.cumsum(counts * centre)
    m0 = s0 / np.maximum(w0, 1)
    m1 = (s0[-1] - s0) / np.maximum(w1, 1)
    return float(centre[np.argmax(w0 * w1 * (m0 - m1) ** 2)])


def group_quantiles(labels: np.ndarray, values: np.ndarray, n: int, fractions) -> tuple:
    """((len(fractions), n) quantiles of `values` per label 0..n-1, linear between ranks (NaN where
    a label has none), (n,) counts), by one sort."""
    count = np.bincount(labels, minlength=n)
    out = np.full((len(fractions), n), np.nan)
    has = np.flatnonzero(count > 0)
    if len(has) == 0:
        return out, count
    ordered = values[np.lexsort((values, labels))]
    first = (np.cumsum(count) - count)[has]
    for i, fraction in enumerate(fractions):  # a few quantiles, each vectorised over the labels
        pos = first + fraction * (count[has] - 1)
        lo = np.floor(pos).astype(np.int64)
        hi = np.minimum(lo + 1, first + count[has] - 1)
        out[i, has] = ordered[lo] + (pos - lo) * (ordered[hi] - ordered[lo])
    return out, count


def roof_region_floor(dense: np.ndarray, point_cell: np.ndarray, roughness: np.ndarray, split_m: float,
                      scatter: Optional[np.ndarray] = None) -> np.ndarray:
    """Per cell, the roughness a roof region allows its cells (0 elsewhere): regions of `dense` cells
    (8-connected) whose points (`point_cell`: flat cell index of each point of `roughness`) are one
    roof, smoother than `split_m` as a whole (median) and narrow above it (sigma from the upper
    quartile at most ROOF_MAX_RELATIVE_SPREAD of the median), allow median + ROOF_TAIL_SIGMAS sigmas
    (from the lower quartile), below the FOLIAGE_FLOOR_PERCENTILE of the points of regions rougher
    than `split_m` as a whole and within ROUGHNESS_LIMIT_M. With `scatter` (height_scatter of the
    same points), a region of which fewer than ROOF_MAX_FOLIAGE_SHARE of the points are
    foliage_like is judged on its other points alone, and is smooth whatever its median."""
    regions, n = ndimage.label(dense, structure=np.ones((3, 3), bool))
    floor = np.zeros(dense.shape)
    ok = np.isfinite(roughness)
    region, r = regions.ravel()[point_cell[ok]], roughness[ok]  # region 0: outside the dense cells
    if n == 0 or len(r) == 0:
        return floor
    leafy = foliage_like(scatter[ok]) if scatter is not None else np.zeros(len(r), bool)
    leafy_share = np.bincount(region, leafy, minlength=n + 1) / np.maximum(np.bincount(region, minlength=n + 1), 1)
    mostly_roof = leafy_share < ROOF_MAX_FOLIAGE_SHARE if scatter is not None else np.zeros(n + 1, bool)
    judged = ~(leafy & mostly_roof[region])  # a mostly roof-like region without its foliage-like points
    (q25, median, q75), count = group_quantiles(region[judged], r[judged], n + 1, (0.25, 0.5, 0.75))
    sigma_high = (q75 - median) / NORMAL_QUARTILE_Z  # attached foliage widens the upper half ...
    sigma_low = (median - q25) / NORMAL_QUARTILE_Z   # ... the lower half is the roof's own
    enough = count >= MIN_ROUGHNESS_POINTS
    enough[0] = False
    with np.errstate(invalid="ignore"):  # NaN for regions without points: neither roof nor foliage
        roof = enough & ((median <= split_m) | mostly_roof) & (sigma_high <= ROOF_MAX_RELATIVE_SPREAD * median)
        foliage = r[(enough & ~roof & (median > split_m))[region]]
    if not roof.any():
        return floor
    cap = ROUGHNESS_LIMIT_M[1]
    if len(foliage) >= MIN_ROUGHNESS_POINTS:
        cap = min(cap, float(np.percentile(foliage, FOLIAGE_FLOOR_PERCENTILE)))
    level = np.where(roof, np.minimum(median + ROOF_TAIL_SIGMAS * sigma_low, cap), 0.0)
    return level[regions]


def foliage_like(scatter: np.ndarray) -> np.ndarray:
    """Bool per point: rougher in height_scatter than Otsu's split of the cloud's (none when too
    few points to split)."""
    finite = np.isfinite(scatter)
    if np.count_nonzero(finite) < MIN_ROUGHNESS_POINTS:
        return np.zeros(len(scatter), bool)
    with np.errstate(invalid="ignore"):
        return scatter > otsu_threshold(scatter)


def derive_building_mask(cloud: PointCloud, dtm: Raster, cell_size_m: float = 0.5,
                         mask_height_m: float = 2.0, seed_height_m: float = 4.0,
                         min_area_m2: float = 20.0, min_width_m: float = 2.0,
                         max_roughness_m: Optional[float] = None, min_excess_green: float = 0.15,
                         progress: Progress = NO_PROGRESS, surface: Optional[tuple] = None,
                         roughness_split_m: Optional[float] = None, height: Optional[np.ndarray] = None,
                         height_scatter_cue: bool = True) -> Raster:
    """Uint8 building mask (1 building, 0 not) from height above the DTM, roughness and colour:
    cells mostly covered by points mask_height_m above the DTM whose mean roughness (over 3 x 3
    cells) stays below max_roughness_m (None: from the cloud, see auto_roughness_limit_m; with RGB
    scaled by GREEN_LIMIT_FACTOR where most points are green, OTHER_LIMIT_FACTOR elsewhere; with the
    cloud's own split, not green cells of a roof region may be as rough as its roof allows, see
    roof_region_floor), grouped in regions that hold a cell seed_height_m high; small
    (< min_area_m2) and thin (< min_width_m) parts dropped, holes smaller than min_area_m2 closed.
    `height`: height_above_dtm of the cloud on this DTM, when the caller has it. `height_scatter_cue`:
    judge roof regions with height_scatter too (see roof_region_floor)."""
    if len(cloud) == 0:
        raise RoofReconError("The point cloud is empty: cannot derive a building mask")
    xyz = cloud.xyz
    transform, shape = grid_for_bounds(*_xy_bounds(xyz), cell_size_m)
    out = Raster(np.zeros(shape, np.uint8), transform, cloud.crs_wkt or dtm.crs_wkt, None)
    with np.errstate(invalid="ignore"):
        height = height_above_dtm(xyz, dtm) if height is None else height
        above = np.flatnonzero(height >= mask_height_m)
    progress.update(0.1)
    if len(above) == 0:
        progress.info(f"No point is {mask_height_m:g} m above the DTM: the building mask is empty")
        return out
    roughness, green = surface_at(cloud, above, surface)
    # The cloud's own split may fall inside a roof's mode; a given one (a mosaic's, shared by its
    # tiles so that a building does not change with the tile) or a given limit stays as it is.
    own_split = max_roughness_m is None and roughness_split_m is None
    if max_roughness_m is None:
        max_roughness_m = roughness_split(roughness, roughness_split_m)
    progress.update(0.7)
    cells = shape[0] * shape[1]
    row, col, _ = out.cell_index(xyz[:, :2])
    key = row * shape[1] + col

    def cell_sum(index, weights=None):
        return np.bincount(key[index], weights, minlength=cells).reshape(shape).astype(np.float64)

    n_above = cell_sum(above)
    h_sum = cell_sum(above, height[above])
    # Means over 3 x 3 cells: single noisy points neither make nor break a cell.
    box = [ndimage.uniform_filter(a, 3, mode="nearest") for a in (
        cell_sum(slice(None)), n_above, cell_sum(above, roughness), cell_sum(above, green > min_excess_green))]
    n_box = np.maximum(box[1], 1e-9)
    rough = box[2] / n_box
    limit = np.full(shape, max_roughness_m)
    green_cell = box[3] / n_box > 0.5 if cloud.rgb is not None else np.zeros(shape, bool)
    if cloud.rgb is not None:  # colour is the surer cue: green lowers the bar (a green roof stays smooth)
        limit = np.where(green_cell, GREEN_LIMIT_FACTOR, OTHER_LIMIT_FACTOR) * max_roughness_m
    dense = (n_above > 0) & (2 * box[1] >= box[0])
    if own_split:
        scatter = height_scatter(xyz[above], SCATTER_NEIGHBOURS) if height_scatter_cue else None
        floor = roof_region_floor(dense, key[above], roughness, max_roughness_m, scatter)
        limit = np.maximum(limit, np.where(green_cell, 0.0, floor))
    candidate = dense & (rough <= limit)
    seed = candidate & (h_sum >= seed_height_m * np.maximum(n_above, 1))
    # Close one-cell voids (matching gaps) before the opening drops thin structures.
    candidate = ndimage.binary_closing(candidate, np.ones((3, 3), bool), border_value=0) | candidate
    width = max(int(round(min_width_m / cell_size_m)), 1)
    if width > 1:
        candidate = ndimage.binary_opening(candidate, np.ones((width, width), bool))
    regions, n_regions = ndimage.label(candidate, structure=np.ones((3, 3), bool))
    if n_regions:
        area = np.bincount(regions.ravel(), minlength=n_regions + 1) * cell_size_m ** 2
        seeded = np.bincount(regions.ravel(), weights=seed.ravel(), minlength=n_regions + 1) > 0
        keep = seeded & (area >= min_area_m2)
        keep[0] = False
        mask = keep[regions]
        holes, n_holes = ndimage.label(ndimage.binary_fill_holes(mask) & ~mask)
        if n_holes:  # small holes are voids; large ones are courtyards and stay open
            hole_area = np.bincount(holes.ravel(), minlength=n_holes + 1) * cell_size_m ** 2
            small = hole_area < min_area_m2
            small[0] = False
            mask |= small[holes]
        out.array[mask] = 1
    progress.update(1.0)
    if not out.array.any():
        progress.info("No building region found: the derived building mask is empty")
    return out


def cluster_footprints(xyz: np.ndarray, cluster_id: np.ndarray, dtm: Optional[Raster] = None,
                       alpha_m: Optional[float] = None, thin_cell_m: float = 0.25) -> List[Dict[str, object]]:
    """One concave-hull (alpha-shape) footprint per cluster with its point count and heights above
    the DTM (absolute heights without one). alpha_m defaults to three point spacings."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    cluster_id = np.asarray(cluster_id).reshape(-1)
    heights = xyz[:, 2] if dtm is None else height_above_dtm(xyz, dtm)
    ids = cluster_id[cluster_id >= 0]
    if len(ids) == 0:
        return []
    order = np.argsort(cluster_id, kind="stable")
    ordered = cluster_id[order]
    footprints = []
    for cid in np.unique(ids):
        members = order[np.searchsorted(ordered, cid, "left"):np.searchsorted(ordered, cid, "right")]
        xy = xyz[members, :2]
        # One point per small cell keeps the triangulation small on dense lidar.
        _, first = np.unique(np.floor(xy / thin_cell_m).astype(np.int64), axis=0, return_index=True)
        thin = xy[first]
        alpha = alpha_m if alpha_m is not None else default_alpha_m(max(point_spacing_m(thin), thin_cell_m))
        polygon = alpha_shape(thin, alpha)
        if polygon.is_empty:
            polygon = MultiPoint(thin.tolist()).convex_hull.buffer(thin_cell_m)
        h = heights[members]
        h = h[np.isfinite(h)]
        footprints.append(dict(
            cluster_id=int(cid), polygon=polygon, n_points=int(len(members)),
            min_height_m=float(h.min()) if len(h) else float("nan"),
            median_height_m=float(np.median(h)) if len(h) else float("nan"),
            max_height_m=float(h.max()) if len(h) else float("nan")))
    return footprints
