"""Benchmark of stages 1-3 (ground/DTM, building points and clusters, smoothing and hole filling):
quality on synthetic scenes and on real lidar from ../shared/data, speed and memory by size.

    PROJ_DATA=/usr/share/proj .venv/bin/python benchmarks/bench_preparation.py [--seeds 0,1] [--size 300]
        [--millions 0.5,2,6] [--no-speed] [--no-quality]

Prints Markdown tables and writes bench_output/bench_preparation.json.
- DTM: 68th percentile of |DTM - true DTM| and share of cells within 1 m (CORE3D terrain metric);
  on lidar the reference DTM is made from the file's class-2 points.
- Building points: per-point precision / recall of "building" against truth_building_id (synthetic)
  or class 6 (lidar), with the scene's imperfect input mask (as is, grown, and through the
  algorithm's default chain: aligned, missed buildings added, crowns dropped, grown), the true mask,
  and the derived mask; on lidar also a map-like mask (the class-6 cells moved 1 m) as is and
  through the algorithm's default chain.
- Clusters: truth buildings vs clusters, merged (a cluster holding two buildings) and split counts.
- Speed: every stage runs in its own subprocess on a generated 6 points/m2 scene of 0.5, 2 and 6
  million points; seconds and peak resident memory (VmHWM, inputs included) per stage.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO, ".build", "plugins"))
if not os.path.exists(os.path.join(REPO, ".build", "plugins", "roofrecon")):
    os.makedirs(os.path.join(REPO, ".build", "plugins"), exist_ok=True)
    os.symlink(REPO, os.path.join(REPO, ".build", "plugins", "roofrecon"))

from roofrecon.core.preparation.extraction import extract_building_points  # noqa: E402
from roofrecon.core.preparation.building_points import (building_points, cluster_footprints, derive_building_mask,  # noqa: E402
                                            euclidean_clusters, grow_beyond_mask, height_above_dtm)
from roofrecon.core.preparation.ground_filter import dtm_from_ground, ground_filter  # noqa: E402
from roofrecon.core.preparation.mask_refinement import shifted  # noqa: E402
from roofrecon.core.preparation.smoothing import fill_holes, median_filter_heights, moving_least_squares  # noqa: E402
from roofrecon.core.raster import Raster, grid_for_bounds  # noqa: E402

OUT = os.path.join(REPO, "bench_output")
LIDAR = (("IGN LiDAR HD (RGB)", "ign_lidarhd_rgb/870000_6618000.subset.postValidation.laz"),
         ("IGN St Barth", "ign_st_barth/St_Barth_RGAF09_UTM20N_IGN_1988_SB_subset_100m.laz"),
         ("AHN Amsterdam 1", "ahn_amsterdam/ahn_2386_9702.laz"),
         ("AHN Amsterdam 2", "ahn_amsterdam/ahn_2397_9705.laz"))
NOISE_CLASSES = (7, 18)
LIDAR_MASK_OFFSET_M = (0.8, -0.6)


def bounds_of(xyz):
    return (*xyz[:, :2].min(axis=0), *xyz[:, :2].max(axis=0))


def dtm_error(dtm: Raster, truth: Raster) -> dict:
    x, y = dtm.cell_centers()
    ref = truth.sample(np.c_[x.ravel(), y.ravel()])
    ok = np.isfinite(ref)
    err = np.abs(dtm.array.ravel()[ok].astype(np.float64) - ref[ok])
    return {"dtm_p68_m": float(np.percentile(err, 68)), "dtm_within_1m": float(np.mean(err <= 1.0))}


def precision_recall(selected, truth) -> dict:
    tp = int(np.count_nonzero(selected & truth))
    return {"precision": tp / max(int(selected.sum()), 1), "recall": tp / max(int(truth.sum()), 1)}


def cluster_counts(cluster_id, truth_id, share=0.1, min_points=50) -> dict:
    """Truth buildings vs clusters over the building points: merged = clusters holding >= share of
    their points from two or more buildings; split = buildings with >= share in two or more clusters."""
    ok = (cluster_id >= 0) & (truth_id >= 0)
    c, t = cluster_id[ok], truth_id[ok]
    n_truth = int(np.count_nonzero(np.bincount(truth_id[truth_id >= 0]) >= min_points)) if (truth_id >= 0).any() else 0
    if len(c) == 0:
        return {"truth_buildings": n_truth, "clusters": 0, "merged": 0, "split": 0, "missed": n_truth}
    pairs, counts = np.unique(np.c_[c, t], axis=0, return_counts=True)
    per_cluster = np.bincount(c)[pairs[:, 0]]
    per_truth = np.bincount(t)[pairs[:, 1]]
    big_c = counts >= share * per_cluster
    big_t = counts >= share * per_truth
    merged = int(np.count_nonzero(np.bincount(pairs[big_c, 0]) >= 2))
    split = int(np.count_nonzero(np.bincount(pairs[big_t, 1]) >= 2))
    found = np.unique(pairs[big_t, 1])
    truth_sizes = np.bincount(truth_id[truth_id >= 0])
    missed = int(np.count_nonzero(truth_sizes >= min_points)) - int(np.count_nonzero(truth_sizes[found] >= min_points))
    return {"truth_buildings": n_truth, "clusters": int(cluster_id.max()) + 1, "merged": merged, "split": split,
            "missed": missed}


def synthetic_quality(seed: int, size_m: float) -> dict:
    from roofrecon.core.synthetic.scene import generate_scene

    scene = generate_scene(seed=seed, size_m=size_m)
    cloud = scene.cloud
    truth_id = cloud.extra["truth_building_id"]
    truth = truth_id >= 0
    ground = ground_filter(cloud.xyz)
    dtm = dtm_from_ground(cloud.xyz[ground], scene.truth_dtm.bounds, 0.5, cloud.crs_wkt)
    row = {"scene": f"synthetic seed {seed} ({size_m:g} m)", "points": len(cloud),
           "roof_as_ground": float(np.mean(ground[truth]))}
    row.update(dtm_error(dtm, scene.truth_dtm))
    derived = derive_building_mask(cloud, dtm)
    for name, mask in (("input mask", scene.building_mask), ("true mask", scene.truth_mask), ("derived mask", derived)):
        selected = building_points(cloud.xyz, dtm, mask, crs_wkt=cloud.crs_wkt)
        row[name] = precision_recall(selected, truth)
        if name == "input mask":
            ids = np.full(len(cloud), -1, np.int32)
            ids[selected] = euclidean_clusters(cloud.xyz[selected])
            row["clusters (input mask)"] = cluster_counts(ids, truth_id)
            height = height_above_dtm(cloud.xyz, dtm)
            row["input mask, grown 2 m"] = precision_recall(grow_beyond_mask(cloud, height, ids) >= 0, truth)
            row["input mask, algorithm defaults"] = precision_recall(
                default_chain(cloud, dtm, mask) >= 0, truth)
        if name == "true mask":
            row["smoothing"] = smoothing_quality(cloud.xyz[selected & truth], truth_id[selected & truth], scene)
    return row


def class_mask(xyz, bounds, cell_m=0.5) -> Raster:
    """Uint8 mask of the cells holding a point, one-cell gaps closed."""
    from scipy import ndimage

    transform, shape = grid_for_bounds(*bounds, cell_m)
    mask = Raster(np.zeros(shape, np.uint8), transform)
    row, col, _ = mask.cell_index(xyz[:, :2])
    mask.array[row, col] = 1
    mask.array[:] = ndimage.binary_closing(mask.array, np.ones((3, 3), bool)) | mask.array
    return mask


def default_chain(cloud, dtm, mask):
    """cluster_id as "Extract building points" makes it with its defaults: the mask aligned to the
    points (3 m), the buildings it misses added from the derived mask, tree crowns on buildings
    dropped, clusters grown 2 m."""
    return extract_building_points(cloud, dtm, mask).cluster_id


def smoothing_quality(roof_xyz, roof_id, scene) -> dict:
    """Roof height error against the noise-free DSM before and after MLS + median filtering, and
    where the hole-filling points land (inside true footprints, height error)."""
    def p68(xyz):  # 68th percentile of |dz|: roof edges smeared into the ground would swamp an RMS
        d = np.abs(xyz[:, 2] - scene.truth_dsm.sample_bilinear(xyz[:, :2]))
        return float(np.nanpercentile(d, 68))

    smoothed = median_filter_heights(moving_least_squares(roof_xyz, cluster_id=roof_id), cluster_id=roof_id)
    new = fill_holes(smoothed, cluster_id=roof_id)
    inside = scene.truth_mask.sample(new[:, :2], 0) > 0 if len(new) else np.zeros(0, bool)
    return {"roof_p68_before_m": p68(roof_xyz), "roof_p68_after_m": p68(smoothed), "filled_points": int(len(new)),
            "filled_inside_footprints": float(inside.mean()) if len(new) else float("nan"),
            "filled_p68_m": p68(new) if len(new) else float("nan")}


def lidar_quality(shared: str, seed: int) -> list:
    from roofrecon.core.io.point_cloud_io import read_point_cloud
    from roofrecon.core.synthetic.satellite_noise import degrade_to_satellite

    rows = []
    for name, rel in LIDAR:
        path = os.path.join(shared, rel)
        if not os.path.exists(path):
            continue
        raw = read_point_cloud(path)
        raw = raw.subset(~np.isin(raw.classification, NOISE_CLASSES))
        # The reference terrain comes from the raw file's class 2: degrading smears some ground points
        # up to roof height while keeping their class.
        reference_ground = raw.xyz[raw.classification == 2]
        for variant, cloud in (("raw lidar", raw), ("satellite-like", degrade_to_satellite(raw, seed=seed))):
            truth = cloud.classification == 6
            ground = ground_filter(cloud.xyz)
            bounds = bounds_of(cloud.xyz)
            dtm = dtm_from_ground(cloud.xyz[ground], bounds, 0.5)
            row = {"scene": f"{name}, {variant}", "points": len(cloud),
                   "roof_as_ground": float(np.mean(ground[truth])) if truth.any() else float("nan")}
            if len(reference_ground):
                row.update(dtm_error(dtm, dtm_from_ground(reference_ground, bounds_of(raw.xyz), 0.5)))
            selected = building_points(cloud.xyz, dtm, derive_building_mask(cloud, dtm))
            row["derived mask"] = precision_recall(selected, truth)
            row["height only"] = precision_recall(building_points(cloud.xyz, dtm, None), truth)
            if truth.any():  # a map-like mask: the class-6 footprint offset as a satellite cloud would be
                mask = shifted(class_mask(cloud.xyz[truth], bounds), *LIDAR_MASK_OFFSET_M)
                row["class-6 mask offset 1 m"] = precision_recall(building_points(cloud.xyz, dtm, mask), truth)
                row["class-6 mask offset 1 m, algorithm defaults"] = precision_recall(
                    default_chain(cloud, dtm, mask) >= 0, truth)
            rows.append(row)
    return rows


# ---- speed: one subprocess per stage and size -------------------------------------------------

def stage_worker(stage: str, folder: str) -> dict:
    """Run one stage on the inputs saved in folder; save its outputs there; return the timing."""
    data = dict(np.load(os.path.join(folder, "inputs.npz")))
    if os.path.exists(os.path.join(folder, "outputs.npz")):
        data.update(np.load(os.path.join(folder, "outputs.npz")))
    xyz = data["xyz"]
    start = time.perf_counter()
    result = {}
    if stage == "ground filter + DTM":
        ground = ground_filter(xyz)
        dtm = dtm_from_ground(xyz[ground], bounds_of(xyz), 0.5)
        result = {"dtm": dtm.array, "dtm_transform": np.array(dtm.transform)[:6]}
    else:
        from affine import Affine

        dtm = Raster(data["dtm"], Affine(*data["dtm_transform"]))
        mask = Raster(data["mask"], Affine(*data["mask_transform"]))
        if stage == "building points + clusters":
            from roofrecon.core.point_cloud import PointCloud

            all_ids = default_chain(PointCloud(xyz, data["rgb"]), dtm, mask)
            selected = all_ids >= 0
            result = {"selected": selected, "ids": all_ids[selected]}
        elif stage == "derived mask":
            from roofrecon.core.point_cloud import PointCloud

            derive_building_mask(PointCloud(xyz, data["rgb"]), dtm)
        elif stage == "MLS + median + hole filling":
            roof = xyz[data["selected"]]
            smoothed = moving_least_squares(roof, cluster_id=data["ids"])
            smoothed = median_filter_heights(smoothed, cluster_id=data["ids"])
            fill_holes(smoothed, cluster_id=data["ids"])
        elif stage == "cluster footprints":
            cluster_footprints(xyz[data["selected"]], data["ids"], dtm)
    seconds = time.perf_counter() - start
    if result:
        previous = dict(np.load(os.path.join(folder, "outputs.npz"))) if os.path.exists(
            os.path.join(folder, "outputs.npz")) else {}
        previous.update(result)
        np.savez(os.path.join(folder, "outputs.npz"), **previous)
    return {"seconds": seconds, "peak_gb": peak_rss_gb(),
            "points": int(len(xyz)), "building_points": int(data["selected"].sum()) if "selected" in data else None}


def peak_rss_gb() -> float:
    """Peak resident memory of this process: VmHWM (ru_maxrss survives exec, so it would report
    the parent's peak)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024 ** 2
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 ** 2


STAGES = ("ground filter + DTM", "building points + clusters", "derived mask", "MLS + median + hole filling",
          "cluster footprints")


def speed(millions: float, seed: int) -> dict:
    from roofrecon.core.synthetic.scene import generate_scene

    density = 6.0
    size = float(np.sqrt(millions * 1e6 / density))
    scene = generate_scene(seed=seed, size_m=size, density_per_m2=density)
    with tempfile.TemporaryDirectory(dir=OUT) as folder:
        m = scene.building_mask
        np.savez(os.path.join(folder, "inputs.npz"), xyz=scene.cloud.xyz, rgb=scene.cloud.rgb, mask=m.array,
                 mask_transform=np.array(m.transform)[:6])
        n = len(scene.cloud)
        del scene
        rows = {}
        for stage in STAGES:
            proc = subprocess.run([sys.executable, os.path.abspath(__file__), "--stage", stage, "--folder", folder],
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                raise RuntimeError(proc.stderr[-3000:])
            rows[stage] = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"millions": millions, "points": n, "size_m": size, "stages": rows}


# ---- report ---------------------------------------------------------------------------------

def fmt(v, digits=3):
    return "-" if v is None else (f"{v:.{digits}f}" if isinstance(v, float) else str(v))


def print_quality(rows):
    print("\n## Quality\n")
    print("| scene | points | roof pts as ground | DTM p68 (m) | DTM cells within 1 m | mask | precision | recall |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        for mask in ("input mask", "input mask, grown 2 m", "input mask, algorithm defaults", "true mask",
                     "derived mask", "height only", "class-6 mask offset 1 m",
                     "class-6 mask offset 1 m, algorithm defaults"):
            if mask in r:
                print(f"| {r['scene']} | {r['points']} | {fmt(r['roof_as_ground'])} | {fmt(r.get('dtm_p68_m'))} | "
                      f"{fmt(r.get('dtm_within_1m'))} | {mask} | {fmt(r[mask]['precision'])} | {fmt(r[mask]['recall'])} |")
    smoothed = [r for r in rows if "smoothing" in r]
    if smoothed:
        print("\n| scene | roof p68 abs(z - true DSM) before (m) | after MLS + median (m) | hole-filling points | "
              "of them inside true footprints | their p68 error (m) |\n|---|---|---|---|---|---|")
        for r in smoothed:
            q = r["smoothing"]
            print(f"| {r['scene']} | {fmt(q['roof_p68_before_m'])} | {fmt(q['roof_p68_after_m'])} | "
                  f"{q['filled_points']} | {fmt(q['filled_inside_footprints'])} | {fmt(q['filled_p68_m'])} |")
    clustered = [r for r in rows if "clusters (input mask)" in r]
    if clustered:
        print("\n| scene | truth buildings | clusters | merged | split | missed |\n|---|---|---|---|---|---|")
        for r in clustered:
            c = r["clusters (input mask)"]
            print(f"| {r['scene']} | {c['truth_buildings']} | {c['clusters']} | {c['merged']} | {c['split']} | "
                  f"{c['missed']} |")


def print_speed(rows):
    print("\n## Speed and memory (2 cores; each stage in its own process, peak RSS includes its inputs)\n")
    print("| points | building points | stage | seconds | peak GB |\n|---|---|---|---|---|")
    for r in rows:
        for stage, s in r["stages"].items():
            bp = r["stages"]["cluster footprints"]["building_points"]
            print(f"| {r['points']:,} | {bp:,} | {stage} | {s['seconds']:.1f} | {s['peak_gb']:.2f} |")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--size", type=float, default=300.0)
    parser.add_argument("--millions", default="0.5,2,6")
    parser.add_argument("--no-speed", action="store_true")
    parser.add_argument("--no-quality", action="store_true")
    parser.add_argument("--stage", help=argparse.SUPPRESS)
    parser.add_argument("--folder", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.stage:
        print(json.dumps(stage_worker(args.stage, args.folder)))
        return
    os.makedirs(OUT, exist_ok=True)
    report = {}
    if not args.no_quality:
        rows = [synthetic_quality(int(s), args.size) for s in args.seeds.split(",")]
        shared = os.path.join(os.path.dirname(REPO), "shared", "data")
        if os.path.isdir(shared):
            rows += lidar_quality(shared, seed=0)
        report["quality"] = rows
        print_quality(rows)
    if not args.no_speed:
        report["speed"] = [speed(float(m), seed=7) for m in args.millions.split(",")]
        print_speed(report["speed"])
    with open(os.path.join(OUT, "bench_preparation.json"), "w") as f:
        json.dump(report, f, indent=1, default=float)


if __name__ == "__main__":
    main()
