"""Benchmark of the building mask derived from the points when no mask is given (issue 23 row 14):
how much of each building it clusters, in how many fragments, how many tree points it admits, and
the roughness limits it used; each scene with Otsu's split alone (as before the roof regions) and
with the roof regions' own limits (core/preparation/building_points.py roof_region_floor).

    PROJ_DATA=/usr/share/proj .venv/bin/python benchmarks/bench_derived_mask.py [--seeds 0-7]
        [--rich-seeds 0] [--rich-size 200] [--presets legacy,rough,pleiades,smooth,sharp]

Two families of scenes, both through the pipeline's chain without a mask (cloth ground filter, DTM,
extract_building_points):
- one building, no colour, 0.3 m noise, 40 and 60 m tiles alternately: few or no trees, where
  Otsu's split between roof and foliage roughness falls inside the roof mode;
- the normal synthetic scenes (--rich-size, many trees), without and with colour, per noise preset
  (the held-out presets are left out: they judge the robustness benchmark alone).
Per scene and method: share of the truth building points in a cluster, share in each building's
largest cluster (mean / worst building), fragments (clusters holding >= FRAGMENT_SHARE of a
building's points, summed over buildings), tree points (truth class 5) in a cluster, Otsu's split
and the highest limit a roof region raised its cells to (m). Prints a Markdown table.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from unittest import mock

import numpy as np
from scipy import ndimage

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO, ".build", "plugins"))
if not os.path.exists(os.path.join(REPO, ".build", "plugins", "roofrecon")):
    os.makedirs(os.path.join(REPO, ".build", "plugins"), exist_ok=True)
    os.symlink(REPO, os.path.join(REPO, ".build", "plugins", "roofrecon"))

from roofrecon.core.point_cloud import CLASS_VEGETATION, PointCloud  # noqa: E402
from roofrecon.core.preparation import building_points as bp  # noqa: E402
from roofrecon.core.preparation.extraction import extract_building_points  # noqa: E402
from roofrecon.core.preparation.ground_filter import dtm_from_ground, ground_filter  # noqa: E402
from roofrecon.core.raster import Raster, grid_for_bounds  # noqa: E402
from roofrecon.core.synthetic.noise_models import HELD_OUT_PRESETS  # noqa: E402
from roofrecon.core.synthetic.scene import TRUTH_BUILDING_ID, generate_scene  # noqa: E402

ONE_BUILDING_NOISE_M = 0.3     # the case: one building, 0.3 m of height noise, no colour
ONE_BUILDING_SIZES_M = (40.0, 60.0)
FRAGMENT_SHARE = 0.02          # a cluster is a fragment of a building when it holds 2 % of its points
MIN_BUILDING_POINTS = 50       # buildings with fewer truth points (cut by the tile edge) are not judged
MIN_HEIGHT_M = 2.0             # extract_building_points' default
CELL_M = 0.5                   # derive_building_mask's default cell
METHODS = ("Otsu only", "roof regions")


def limits(cloud: PointCloud, dtm) -> tuple:
    """Otsu's split and the highest limit a roof region raises its cells to (None: none raises), as
    derive_building_mask computes them."""
    with np.errstate(invalid="ignore"):
        height = bp.height_above_dtm(cloud.xyz, dtm)
        above = np.flatnonzero(height >= MIN_HEIGHT_M)
    roughness = bp.roughness_and_green(cloud.subset(above))[0]
    split = bp.roughness_split(roughness)
    transform, shape = grid_for_bounds(*cloud.xyz[:, :2].min(axis=0), *cloud.xyz[:, :2].max(axis=0), CELL_M)
    row, col, _ = Raster(np.zeros(shape, np.uint8), transform).cell_index(cloud.xyz[:, :2])
    key = row * shape[1] + col
    count = [ndimage.uniform_filter(np.bincount(k, minlength=shape[0] * shape[1]).reshape(shape).astype(float),
                                    3, mode="nearest") for k in (key, key[above])]
    n_above = np.bincount(key[above], minlength=shape[0] * shape[1]).reshape(shape)
    scatter = bp.height_scatter(cloud.xyz[above], bp.SCATTER_NEIGHBOURS)
    floor = bp.roof_region_floor((n_above > 0) & (2 * count[1] >= count[0]), key[above], roughness, split,
                                 scatter)
    return split, float(floor.max()) if floor.max() > split else None


def measure(cloud: PointCloud, truth_id: np.ndarray, tree: np.ndarray, dtm, otsu_only: bool) -> dict:
    start = time.perf_counter()
    # Otsu only: no roof region raises its cells' limit, the derived mask of before roof_region_floor
    with mock.patch.object(bp, "roof_region_floor", lambda dense, *_: np.zeros(dense.shape)) if otsu_only \
            else contextlib.nullcontext():
        ids = extract_building_points(cloud, dtm, None).cluster_id
    seconds = time.perf_counter() - start
    judged = np.flatnonzero(np.bincount(truth_id[truth_id >= 0]) >= MIN_BUILDING_POINTS)
    on = np.isin(truth_id, judged)
    largest, fragments = [], 0
    for b in judged:  # a handful of buildings per scene
        member = truth_id == b
        counts = np.bincount(ids[member & (ids >= 0)], minlength=1)
        largest.append(counts.max() / member.sum())
        fragments += int(np.count_nonzero(counts >= FRAGMENT_SHARE * member.sum()))
    return {"buildings": len(judged), "clustered": float(np.count_nonzero(on & (ids >= 0)) / max(on.sum(), 1)),
            "largest": float(np.mean(largest)) if largest else float("nan"),
            "worst": float(np.min(largest)) if largest else float("nan"), "fragments": fragments,
            "tree_points": int(np.count_nonzero(tree & (ids >= 0))), "trees": int(tree.sum()), "seconds": seconds}


def pipeline_dtm(cloud: PointCloud):
    ground = ground_filter(cloud.xyz)
    bounds = (*cloud.xyz[:, :2].min(axis=0), *cloud.xyz[:, :2].max(axis=0))
    return dtm_from_ground(cloud.xyz[ground], bounds, 0.5, cloud.crs_wkt)


def scene_rows(name, scene, colours):
    cloud = scene.cloud
    truth_id = cloud.extra[TRUTH_BUILDING_ID]
    tree = cloud.classification == CLASS_VEGETATION
    dtm = pipeline_dtm(cloud)  # the ground filter does not look at colour: one DTM for both variants
    rows = []
    for coloured in colours:
        variant = cloud if coloured else PointCloud(cloud.xyz, None, cloud.classification, cloud.synthetic,
                                                     cloud.extra, cloud.crs_wkt)
        row = {"scene": f"{name}, {'RGB' if coloured else 'no RGB'}", "limits": limits(variant, dtm)}
        for method in METHODS:
            row[method] = measure(variant, truth_id, tree, dtm, method == "Otsu only")
        rows.append(row)
        print(f"  {row['scene']}: {row['roof regions']['seconds']:.1f} s", file=sys.stderr)
    return rows


def seeds_of(text):
    if "-" in text:
        lo, hi = text.split("-")
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(",") if s]


def pair(row, key, fmt):
    return " / ".join(fmt.format(row[m][key]) for m in METHODS)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", default="0-7", help="one-building scenes ('' for none)")
    parser.add_argument("--rich-seeds", default="0", help="foliage-rich scenes ('' for none)")
    parser.add_argument("--rich-size", type=float, default=200.0)
    parser.add_argument("--presets", default="legacy,rough,pleiades,smooth,sharp")
    args = parser.parse_args()
    presets = [p for p in args.presets.split(",") if p]
    if set(presets) & set(HELD_OUT_PRESETS):
        parser.error(f"the held-out presets {', '.join(HELD_OUT_PRESETS)} judge the robustness benchmark alone")
    rows = []
    for seed in seeds_of(args.seeds):
        size = ONE_BUILDING_SIZES_M[seed % len(ONE_BUILDING_SIZES_M)]
        scene = generate_scene(seed=seed, size_m=size, n_buildings=1, noise_rms_m=ONE_BUILDING_NOISE_M)
        rows += scene_rows(f"one building seed {seed} ({size:g} m)", scene, (False,))
    for seed in seeds_of(args.rich_seeds):
        for preset in presets:
            scene = generate_scene(seed=seed, size_m=args.rich_size, noise_model=preset)
            rows += scene_rows(f"{preset} seed {seed} ({args.rich_size:g} m)", scene, (False, True))
    print(f"\nEach cell: {METHODS[0]} / {METHODS[1]}.\n")
    print("| scene | buildings | building points clustered | largest cluster, mean | largest cluster, worst "
          "| fragments | tree points clustered | trees | split (m) | roof region limit (m) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        split, floor = r["limits"]
        print(f"| {r['scene']} | {r['roof regions']['buildings']} | {pair(r, 'clustered', '{:.3f}')} | "
              f"{pair(r, 'largest', '{:.3f}')} | {pair(r, 'worst', '{:.3f}')} | {pair(r, 'fragments', '{}')} | "
              f"{pair(r, 'tree_points', '{}')} | {r['roof regions']['trees']} | {split:.3f} | "
              f"{'-' if floor is None else f'{floor:.3f}'} |")

if __name__ == "__main__":
    main()
