"""Benchmark of stage 6 (roof primitive fitting): multi-cue hierarchical RANSAC against multi-cue
RANSAC on level 0 only, plain iterative RANSAC and region growing (loose and strict thresholds).

    PROJ_DATA=/usr/share/proj .venv/bin/python benchmarks/bench_ransac.py [--seeds 0-9] [--size 150]
        [--raw] [--no-growth] [--no-lidar] [--tile-million 6] [--threads 1]

Prints Markdown tables and writes bench_output/bench_ransac.json.
- Synthetic: held-out scenes (seeds 0-9; the defaults were tuned on seeds 100-103 and checked on
  104-119 with benchmarks/ransac_diagnostics.py) of the scene
  generator (0.4 m RMS correlated noise, voids, smeared edges). cluster_id = truth building id and
  roof_shape = truth roof shape stand in for the earlier stages; the points are smoothed first as in
  the paper and the pipeline (moving least squares, then the median filter, of core/preprocessing;
  --raw skips that and uses the thresholds for unsmoothed clouds, RAW_PARAMS).
  Per true plane (ISPRS style, one-to-one): a true plane and a fitted primitive match when each covers
  >= 50 % of the other's points; completeness = matched / true planes, correctness = matched / fitted
  primitives (primitives lying >= 50 % on roof clutter the truth does not model are not counted);
  over-segmented = true planes that are the main truth of >= 2 primitives, under-segmented =
  primitives holding >= 2 true planes almost whole. Plane angle error (deg) and offset (m, height
  difference at the true face's centroid) over matched planes; curved radius error (%) over matched
  cylinders and spheres. CPU s per building is the whole fit (curved primitives and records too, the
  same work for every method); 'of which planes' is the time in plane segmentation, where they differ.
- Growth: one L-shaped building (hip + gable wing, 0.4 m noise) of 1k, 5k, 20k and 100k points; per
  variant the fastest of 3 timed runs, taken in turns with the other variants after an untimed round.
- Tile: a generated scene of about --tile-million million points, hierarchical only, measured.
- Lidar: the class-6 points of ../shared/data (Euclidean clusters, flat/sloped from the lidar's own
  slope) with lidar thresholds; no plane truth, so segment counts, fitted share and RMSE.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one thread per process: timings comparable, fair to other jobs

import numpy as np  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO, ".build", "plugins"))
if not os.path.exists(os.path.join(REPO, ".build", "plugins", "roofrecon")):
    os.makedirs(os.path.join(REPO, ".build", "plugins"), exist_ok=True)
    os.symlink(REPO, os.path.join(REPO, ".build", "plugins", "roofrecon"))

from roofrecon.core.primitives.parameters import RansacParameters  # noqa: E402
from roofrecon.core.primitives import fitting as roof_primitives  # noqa: E402
from roofrecon.core.primitives.fitting import fit_roof_primitives  # noqa: E402
from roofrecon.core.evaluation.segmentation_quality import segmentation_quality  # noqa: E402
from bench_models import smoothed_as_the_pipeline as smoothed  # noqa: E402

OUT = os.path.join(REPO, "bench_output")
METHODS = (("hierarchical", "multi-cue hierarchical RANSAC"), ("multicue", "multi-cue RANSAC, level 0 only"),
           ("plain", "plain iterative RANSAC"), ("region_growing", "region growing, loose"),
           ("region_growing_strict", "region growing, strict"))
LIDAR_PARAMS = dict(distance_threshold_m=0.15, sigma_dis_m=0.1, max_plane_mse_m2=0.01, min_points=50)
RAW_PARAMS = dict(distance_threshold_m=0.8, sigma_dis_m=0.5, max_plane_mse_m2=0.25)  # unsmoothed clouds


def scene_input(seed, size_m, raw):
    from roofrecon.core.synthetic.scene import generate_scene

    scene = generate_scene(seed=seed, size_m=size_m)
    c = scene.cloud
    bid = c.extra["truth_building_id"].astype(np.int64)
    shape = c.extra["truth_roof_shape"]
    pid = c.extra["truth_plane_id"].astype(np.int64)
    roof = (bid >= 0) & (shape <= 3)
    xyz = c.xyz if raw else smoothed(c.xyz, bid, roof)
    truth = np.where(roof & (pid >= 0), bid * 1000 + pid, -1)
    faces = {b.building_id * 1000 + f["plane_id"]: f for b in scene.buildings for f in b.faces}
    return xyz, c.rgb, bid, shape, truth, faces


def plane_errors(xyz, truth, prims, q, faces):
    """Angle (deg) and offset (m) of matched planes, radius error (%) of matched curved primitives."""
    angles, offsets, radius = [], [], []
    for t, f in q.matches:
        face, prim = faces.get(int(t)), prims[int(f)]
        if face is None:
            continue
        if face["kind"] == "plane" and prim.kind == "plane":
            n_true = np.asarray(face["params"]["normal"])
            angles.append(np.degrees(np.arccos(min(abs(float(n_true @ prim.params["normal"])), 1.0))))
            c = xyz[truth == t].mean(axis=0)
            z_true = -(n_true[:2] @ c[:2] + face["params"]["d"]) / n_true[2]
            offsets.append(abs(float(prim.height_at(c[None, :2])[0]) - z_true))
        elif face["kind"] == prim.kind:
            r = float(face["params"]["radius"])
            radius.append(100.0 * abs(float(prim.params["radius"]) - r) / r)
    return angles, offsets, radius


class PlanarClock:
    """CPU seconds spent in plane segmentation (the part the methods differ in; the curved fit and the
    primitive records are the same for all) by wrapping roof_primitives.segment_planes, and within it
    the work whose cost does not depend on how many points a level holds: drawing minimal sets (per
    hypothesis, from the level's neighbour table) and the clean-up on level 0 (finish_planes), which a
    pyramid cannot shrink; and the work proportional to the points (scoring, k-NN queries, normals),
    which it does shrink."""

    def __init__(self):
        from roofrecon.core.primitives import hierarchical_ransac, multicue_ransac

        self.seconds = 0.0
        self.size_free_seconds = 0.0
        self.per_point_seconds = 0.0
        roof_primitives.segment_planes = self._timed(roof_primitives.segment_planes, "seconds")
        multicue_ransac.plane_hypotheses = self._timed(multicue_ransac.plane_hypotheses, "size_free_seconds")
        hierarchical_ransac.finish_planes = self._timed(hierarchical_ransac.finish_planes, "size_free_seconds")
        # the work proportional to a level's points, which a pyramid shrinks: scoring hypotheses, the
        # k-NN queries and the normals
        multicue_ransac.score_hypotheses = self._timed(multicue_ransac.score_hypotheses, "per_point_seconds")
        hierarchical_ransac.neighbour_table = self._timed(hierarchical_ransac.neighbour_table, "per_point_seconds")
        hierarchical_ransac.normals_of = self._timed(hierarchical_ransac.normals_of, "per_point_seconds")

    def _timed(self, inner, total):
        def timed(*args, **kwargs):
            t0 = time.process_time()
            try:
                return inner(*args, **kwargs)
            finally:
                setattr(self, total, getattr(self, total) + time.process_time() - t0)
        return timed


def synthetic(seeds, size_m, raw):
    rows = {m: dict(found=0, correct=0, n_true=0, n_fitted=0, over=0, under=0, angles=[], offsets=[],
                    radius=[], seconds=0.0, planar_seconds=0.0, size_free_seconds=0.0, per_point_seconds=0.0,
                    buildings=0, points=0)
            for m, _ in METHODS}
    clock = PlanarClock()
    params = RansacParameters(**RAW_PARAMS) if raw else RansacParameters()
    for seed in seeds:
        xyz, rgb, bid, shape, truth, faces = scene_input(seed, size_m, raw)
        n_buildings = len(np.unique(bid[(bid >= 0) & (shape <= 3)]))
        for method, _ in METHODS:
            t0, planar0, free0, point0 = (time.process_time(), clock.seconds, clock.size_free_seconds,
                                          clock.per_point_seconds)
            pid, prims = fit_roof_primitives(xyz, bid, shape, rgb, params=params, seed=seed, method=method)
            dt = time.process_time() - t0
            rows[method]["planar_seconds"] += clock.seconds - planar0
            rows[method]["size_free_seconds"] += clock.size_free_seconds - free0
            rows[method]["per_point_seconds"] += clock.per_point_seconds - point0
            q = segmentation_quality(truth, pid, min_true_points=30, ignore_unlabelled=True)
            a, o, r = plane_errors(xyz, truth, prims, q, faces)
            row = rows[method]
            for key, value in (("found", q.found), ("correct", q.correct), ("n_true", q.n_true),
                               ("n_fitted", q.n_fitted), ("over", q.over_segmented), ("under", q.under_segmented)):
                row[key] += value
            row["angles"] += a
            row["offsets"] += o
            row["radius"] += r
            row["seconds"] += dt
            row["buildings"] += n_buildings
            row["points"] += int(((bid >= 0) & (shape <= 3)).sum())
        print(f"  scene {seed}: {n_buildings} buildings", file=sys.stderr)
    return rows


def _known_roofs():
    """tests/core/known_roofs.py, the roofs the RANSAC tests fit (tests/ is no package)."""
    spec = importlib.util.spec_from_file_location("known_roofs", os.path.join(REPO, "tests", "core", "known_roofs.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def growth(sizes=(1000, 5000, 20000, 100000), repeats=3):
    kr = _known_roofs()
    out = []
    for n in sizes:
        # hip wing + gable wing, scaled so that the union holds about n points at 6 points/m2
        area_unit = 24.0 * 10.0 + 10.0 * 14.0 - 10.0
        s = np.sqrt(n / 6.0 / area_unit)
        wings = [(0.0, 0.0, 24 * s, 10 * s, 6.0, 30.0, True, False), (7 * s, 11 * s, 10 * s, 14 * s, 6.0, 25.0, False, True)]
        xyz, rgb, truth, _ = kr.gable_wings(wings, 6.0, 0.4, 0)
        xyz = smoothed(xyz, np.zeros(len(xyz), np.int64), np.ones(len(xyz), bool))
        variants = [(m, m, RansacParameters()) for m, _ in METHODS]
        variants += [(m + "_full", m, RansacParameters(score_sample_points=10 ** 9)) for m in ("hierarchical", "multicue")]
        best = {name: np.inf for name, _, _ in variants}
        # the machine is shared: the fastest of a few runs is the cost; the runs go round the
        # variants after one untimed round, so that neither warming up nor a busy spell of the
        # machine falls on one variant only (the first one timed used to look up to 1.6x slower)
        for run in range(repeats + 1):
            for name, method, params in variants:
                t0 = time.process_time()
                pid, prims = fit_roof_primitives(xyz, np.zeros(len(xyz)), np.ones(len(xyz)), rgb, params=params,
                                                 method=method)
                if run:
                    best[name] = min(best[name], time.process_time() - t0)
                else:
                    q = segmentation_quality(truth, pid)
                    out.append(dict(points=len(xyz), method=name, seconds=np.inf, completeness=q.completeness,
                                    correctness=q.correctness, primitives=len(prims)))
        for row in out[-len(variants):]:
            row["seconds"] = best[row["method"]]
        print(f"  growth {len(xyz)} points", file=sys.stderr)
    return out


def tile(million, seed=50):
    from roofrecon.core.synthetic.scene import generate_scene

    size = float(np.sqrt(million * 1e6 / 6.0))
    t0 = time.perf_counter()
    scene = generate_scene(seed=seed, size_m=size)
    gen = time.perf_counter() - t0
    c = scene.cloud
    bid = c.extra["truth_building_id"].astype(np.int64)
    shape = c.extra["truth_roof_shape"]
    t0, w0 = time.process_time(), time.perf_counter()
    pid, prims = fit_roof_primitives(c.xyz, bid, shape, c.rgb, seed=seed)
    dt, wall = time.process_time() - t0, time.perf_counter() - w0
    roof = (bid >= 0) & (shape <= 3)
    return dict(points=len(c), roof_points=int(roof.sum()), buildings=len(np.unique(bid[roof])),
                primitives=len(prims), seconds=dt, wall_seconds=wall, generate_seconds=gen, size_m=size)


def lidar():
    from roofrecon.core.preparation.building_points import euclidean_clusters
    from roofrecon.core.point_cloud import CLASS_BUILDING
    from roofrecon.core.io.point_cloud_io import read_point_cloud
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from lidar_reference import SAMPLES, lidar_roof_shapes, shared_data_folder

    folder = shared_data_folder(REPO)
    out = []
    if folder is None:
        return out
    for name, relative, _ in SAMPLES:
        path = os.path.join(folder, relative)
        if not os.path.isfile(path):
            continue
        cloud = read_point_cloud(path, require_crs=False)
        cloud = cloud.subset(cloud.classification == CLASS_BUILDING)
        if len(cloud) < 100:
            continue
        cid = euclidean_clusters(cloud.xyz, 1.0, 100)
        shape = lidar_roof_shapes(cloud)
        for method in ("hierarchical", "multicue", "plain", "region_growing", "region_growing_strict"):
            t0 = time.process_time()
            pid, prims = fit_roof_primitives(cloud.xyz, cid, shape, cloud.rgb, params=RansacParameters(**LIDAR_PARAMS),
                                             method=method)
            dt = time.process_time() - t0
            ok = (cid >= 0) & (shape <= 3)
            out.append(dict(scene=name, method=method, points=int(ok.sum()), buildings=len(np.unique(cid[ok])),
                            primitives=len(prims), fitted_share=float(np.mean(pid[ok] >= 0)) if ok.any() else 0.0,
                            median_rmse_m=float(np.median([p.rmse_m for p in prims])) if prims else float("nan"),
                            seconds=dt))
        print(f"  lidar {name}", file=sys.stderr)
    return out


def fmt(v, d=2):
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{d}f}"


def markdown(syn, grow, tile_row, lidar_rows, args):
    lines = [f"### Roof primitive fitting on synthetic scenes (seeds {args.seeds}, {args.size:g} m, "
             f"{'raw points, thresholds ' + str(RAW_PARAMS) if args.raw else 'smoothed points, default thresholds'})", "",
             "| method | completeness | correctness | true planes | fitted | over-seg. | under-seg. | "
             "angle err. median (deg) | offset err. median (m) | curved radius err. median (%) | CPU s per building | of which planes "
             "| of which size-free | of which per point |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for method, label in METHODS:
        r = syn[method]
        med = lambda v: float(np.median(v)) if v else float("nan")  # noqa: E731
        lines.append(f"| {label} | {fmt(r['found'] / max(r['n_true'], 1))} | {fmt(r['correct'] / max(r['n_fitted'], 1))} "
                     f"| {r['n_true']} | {r['n_fitted']} | {r['over']} | {r['under']} | {fmt(med(r['angles']), 1)} "
                     f"| {fmt(med(r['offsets']))} | {fmt(med(r['radius']), 1)} | {fmt(r['seconds'] / max(r['buildings'], 1), 3)} "
                     f"| {fmt(r.get('planar_seconds', 0.0) / max(r['buildings'], 1), 3)} "
                     f"| {fmt(r.get('size_free_seconds', 0.0) / max(r['buildings'], 1), 3)} "
                     f"| {fmt(r.get('per_point_seconds', 0.0) / max(r['buildings'], 1), 3)} |")
    base = syn["multicue"]
    bound = base["planar_seconds"] / max(base["planar_seconds"] - base["per_point_seconds"], 1e-9)
    lines.append("(size-free: the part of the plane time that does not depend on how many points a pyramid level "
                 "holds, drawing minimal sets and the level-0 clean-up; per point: scoring hypotheses, k-NN queries "
                 "and normals, the work a pyramid shrinks. A pyramid that made the per-point work free, and added "
                 f"none of its own, would make the planes at most {bound:.2f}x faster than level 0 only here)")
    if grow:
        names = [(m, label) for m, label in METHODS] + [("hierarchical_full", "hierarchical, all points scored"),
                                                        ("multicue_full", "level 0 only, all points scored")]
        lines += ["", "### CPU seconds per building by its size (L-shaped hip + gable, 0.4 m noise, smoothed; "
                  "fastest of 3 runs, in turns)", "",
                  "| points | " + " | ".join(label for _, label in names) + " | speed-up (default / all scored) |",
                  "|---|" + "---|" * (len(names) + 1)]
        for n in sorted({g["points"] for g in grow}):
            cells, sec = [], {}
            for method, _ in names:
                g = next(x for x in grow if x["points"] == n and x["method"] == method)
                sec[method] = g["seconds"]
                cells.append(f"{g['seconds']:.3f} ({g['completeness']:.2f}/{g['correctness']:.2f})")
            ratio = f"{sec['multicue'] / sec['hierarchical']:.1f}x / {sec['multicue_full'] / sec['hierarchical_full']:.1f}x"
            lines.append(f"| {n} | " + " | ".join(cells) + f" | {ratio} |")
        lines.append("(in brackets: completeness/correctness of its 6 true planes; speed-up = level-0 multi-cue "
                     "time / hierarchical time; 'all points scored' switches off the scoring subsample)")
    if tile_row:
        lines += ["", f"### Tile: {tile_row['points']:,} points ({tile_row['size_m']:.0f} m square), "
                      f"{tile_row['roof_points']:,} roof points in {tile_row['buildings']} buildings: "
                      f"hierarchical fit {tile_row['seconds']:.1f} CPU s ({tile_row['wall_seconds']:.1f} s wall on the "
                      f"shared machine), {tile_row['primitives']} primitives (measured, not extrapolated)"]
    if lidar_rows:
        lines += ["", "### Real airborne lidar (class 6, lidar thresholds: "
                  + ", ".join(f"{k}={v}" for k, v in LIDAR_PARAMS.items()) + "; no plane truth)", "",
                  "| scene | method | roof points | buildings | primitives | fitted share | median RMSE (m) | CPU s |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in lidar_rows:
            lines.append(f"| {r['scene']} | {r['method']} | {r['points']} | {r['buildings']} | {r['primitives']} | "
                         f"{fmt(r['fitted_share'])} | {fmt(r['median_rmse_m'], 3)} | {fmt(r['seconds'])} |")
    return "\n".join(lines)


def parse_seeds(text):
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--size", type=float, default=150.0)
    ap.add_argument("--raw", action="store_true", help="fit the raw points (no smoothing), raw-cloud thresholds")
    ap.add_argument("--no-growth", action="store_true")
    ap.add_argument("--no-lidar", action="store_true")
    ap.add_argument("--tile-million", type=float, default=6.0, help="0: no tile run")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    try:
        import torch
        torch.set_num_threads(args.threads)
    except ImportError:
        pass
    syn = synthetic(parse_seeds(args.seeds), args.size, args.raw)
    grow = [] if args.no_growth else growth()
    tile_row = tile(args.tile_million) if args.tile_million > 0 else None
    lidar_rows = [] if args.no_lidar else lidar()
    text = markdown(syn, grow, tile_row, lidar_rows, args)
    print(text)
    os.makedirs(OUT, exist_ok=True)
    with open(os.path.join(OUT, "bench_ransac.json"), "w", encoding="utf-8") as f:
        json.dump({"synthetic": syn, "growth": grow, "tile": tile_row, "lidar": lidar_rows,
                   "args": vars(args)}, f, indent=1, default=float)


if __name__ == "__main__":
    main()
