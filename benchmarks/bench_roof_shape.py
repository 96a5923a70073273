"""Roof shape segmentation accuracy (the paper's Table "Roof shape segmentation accuracy") and speed.

    .venv/bin/python benchmarks/bench_roof_shape.py [--scenes 6] [--size 200] [--threads 2] [--views 1 4]
        [--model models/roof_shape.pt] [--baseline-model old_roof_shape.pt]

Models: the shipped models/roof_shape.pt (synthesized realistic roofs) and models/roof_shape_standard.pt
(standard shapes + Gaussian noise; both made by scripts/train_roof_shape.py, same settings but --source);
the synthesized model also with more views per cluster (--views: the votes of the cluster turned about z);
--baseline-model adds a column for other weights on the same clusters (a retrained model against today's).
Test data never seen in training: generated scenes of seeds 0.. (training used none of them), clusters from
truth_building_id; and the real lidar of ../shared/data made satellite-like (class 6, Euclidean clusters,
labels from the lidar's own geometry, benchmarks/lidar_reference.lidar_roof_shapes: flat under 5 degrees of
roof-face slope (a robust plane over 1.5 m, so step edges and chimneys take their roof's label), else
sloped, facades unscored).
Prints Markdown tables and writes bench_output/roof_shape.json.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
SHARED = os.path.join(os.path.dirname(REPO), "shared", "data")
PAPER = {"AOI1": (10.5, 89.7), "AOI2": (13.1, 91.6), "AOI3 stadium": (62.8, 57.8), "AOI4 domes": (61.2, 93.0),
         "average": (36.9, 83.0)}


def _import_plugin():
    plugins = os.path.join(REPO, ".build", "plugins")
    if not os.path.exists(os.path.join(plugins, "roofrecon")):
        os.makedirs(plugins, exist_ok=True)
        os.symlink(REPO, os.path.join(plugins, "roofrecon"), target_is_directory=True)
    sys.path.insert(0, plugins)


def held_out_scenes(n, size_m):
    from roofrecon.core.synthetic.scene import generate_scene

    for seed in range(n):
        c = generate_scene(seed=seed, size_m=size_m).cloud
        yield f"scene {seed}", c.xyz, c.rgb, c.extra["truth_building_id"], c.extra["truth_roof_shape"]


def real_lidar_roofs():
    """../shared/data lidar made satellite-like, class 6, labels from the clean lidar's slope."""
    from lidar_reference import lidar_roof_shapes
    from roofrecon.core.preparation.building_points import euclidean_clusters
    from roofrecon.core.point_cloud import CLASS_BUILDING
    from roofrecon.core.io.point_cloud_io import read_point_cloud
    from roofrecon.core.synthetic.satellite_noise import degrade_to_satellite

    for path in sorted(glob.glob(os.path.join(SHARED, "*", "*.laz"))):
        cloud = read_point_cloud(path)
        label = lidar_roof_shapes(cloud)
        roof = cloud.subset(cloud.classification == CLASS_BUILDING)
        if len(roof) < 200:
            continue
        label = label[cloud.classification == CLASS_BUILDING]
        sat = degrade_to_satellite(roof.with_dimension("truth_shape", label), seed=0)
        cid = euclidean_clusters(sat.xyz, tolerance_m=2.0, min_points=50)
        yield (os.path.basename(path)[:28], sat.xyz, sat.rgb, cid, sat.extra["truth_shape"].astype(np.uint8))


def curved_recognised(building_id, truth, pred):
    """(recognised, total) buildings with curved truth whose curved points are mostly predicted curved."""
    hits = total = 0
    for b in np.unique(building_id[building_id >= 0]):
        curved = (building_id == b) & ((truth == 2) | (truth == 3))
        if curved.sum() < 20:
            continue
        total += 1
        hits += int(np.mean((pred[curved] == 2) | (pred[curved] == 3)) > 0.5)
    return hits, total


def run(models, datasets, torch):
    from roofrecon.core.evaluation.metrics import roof_shape_accuracy
    from roofrecon.core.roof_shape import segment_roof_shapes

    rows, totals = [], {name: {"confusion": np.zeros((4, 4), np.int64), "curved": [0, 0], "points": 0,
                               "seconds": 0.0} for name in models}
    for label, xyz, rgb, cid, truth in datasets:
        row = {"data": label, "points": int((cid >= 0).sum())}
        for name, (model, views) in models.items():
            t = time.perf_counter()
            pred, _ = segment_roof_shapes(xyz, cid, rgb, model=model, seed=0, views=views)
            dt = time.perf_counter() - t
            scored = (cid >= 0) & (truth < 4)   # lidar walls have no roof shape truth
            acc, _, conf = roof_shape_accuracy(truth[scored], pred[scored])
            hit, tot = curved_recognised(cid, truth, pred)
            row[name] = acc
            row[name + "_curved"] = f"{hit}/{tot}"
            agg = totals[name]
            agg["confusion"] += conf
            agg["curved"][0] += hit
            agg["curved"][1] += tot
            agg["points"] += int(scored.sum())
            agg["seconds"] += dt
        rows.append(row)
        print(f"  {label}: " + ", ".join(f"{n} {row[n]:.3f}" for n in models), flush=True)
    return rows, totals


def print_tables(title, rows, totals):
    names = list(totals)
    print(f"\n### {title}\n")
    print("| data | points | " + " | ".join(f"{n} accuracy (%) | {n} curved found" for n in names) + " |")
    print("|---|---:|" + "---:|---:|" * len(names))
    for r in rows:
        print(f"| {r['data']} | {r['points']} | " + " | ".join(
            f"{100 * r[n]:.1f} | {r[n + '_curved']}" for n in names) + " |")
    for n in names:
        c = totals[n]["confusion"]
        acc = np.trace(c) / max(c.sum(), 1)
        recall = np.diag(c) / np.maximum(c.sum(axis=1), 1)
        print(f"\n{n}: overall {100 * acc:.1f} %, curved buildings recognised "
              f"{totals[n]['curved'][0]}/{totals[n]['curved'][1]}, "
              f"{totals[n]['points'] / max(totals[n]['seconds'], 1e-9):,.0f} points/s")
        print("\n| truth \\ predicted | flat | sloped | cylindrical | spherical | recall (%) |\n|---|---:|---:|---:|---:|---:|")
        for i, cls in enumerate(("flat", "sloped", "cylindrical", "spherical")):
            rec = f"{100 * recall[i]:.1f}" if c[i].sum() else "-"
            print(f"| {cls} | " + " | ".join(str(int(v)) for v in c[i]) + f" | {rec} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--size", type=float, default=200.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--views", type=int, nargs="+", default=[1, 4], help="views per cluster, synthesized model")
    ap.add_argument("--model", default=os.path.join(REPO, "models", "roof_shape.pt"))
    ap.add_argument("--standard-model", default=os.path.join(REPO, "models", "roof_shape_standard.pt"))
    ap.add_argument("--baseline-model", default=None, help="other weights scored beside --model (1 view)")
    args = ap.parse_args(argv)
    _import_plugin()
    import torch

    from roofrecon.core.roof_shape import load_roof_shape_model

    torch.set_num_threads(args.threads)
    synthesized = load_roof_shape_model(args.model)
    models = {("synthesized" if v == 1 else f"synthesized, {v} views"): (synthesized, v) for v in args.views}
    if os.path.isfile(args.standard_model):
        models["standard"] = (load_roof_shape_model(args.standard_model), 1)
    else:
        print(f"(no {args.standard_model}: standard-shape column skipped)")
    if args.baseline_model:
        models["baseline"] = (load_roof_shape_model(args.baseline_model), 1)
    print("held-out generated scenes:", flush=True)
    scene_rows, scene_totals = run(models, held_out_scenes(args.scenes, args.size), torch)
    real_rows, real_totals = [], None
    if os.path.isdir(SHARED):
        print("real lidar made satellite-like:", flush=True)
        real_rows, real_totals = run(models, real_lidar_roofs(), torch)

    print("\n### Paper, Table 'Roof shape segmentation accuracy' (%): standard / ours\n")
    print("| AOI | standard | synthesized |\n|---|---:|---:|")
    for k, (a, b) in PAPER.items():
        print(f"| {k} | {a} | {b} |")
    print_tables(f"Held-out generated scenes (seeds 0-{args.scenes - 1}, {args.size:.0f} m)", scene_rows, scene_totals)
    if real_totals:
        print_tables("Real lidar (../shared/data) made satellite-like, class 6", real_rows, real_totals)

    # Throughput: the synthesized model over the largest scene's clusters, torch threads as set.
    label, xyz, rgb, cid, _ = next(iter(held_out_scenes(1, max(args.size, 300.0))))
    from roofrecon.core.roof_shape import segment_roof_shapes
    n = int((cid >= 0).sum())
    throughput = {}
    for views in args.views:
        t, cpu = time.perf_counter(), time.process_time()
        segment_roof_shapes(xyz, cid, rgb, model=synthesized, seed=0, views=views)
        dt, dcpu = time.perf_counter() - t, time.process_time() - cpu
        load = os.getloadavg()[0]
        throughput[views] = (n / dt, n / dcpu)
        # On a shared machine wall time mostly measures the other jobs; CPU time says what the work costs.
        print(f"\nThroughput, {views} view(s): {n} cluster points in {dt:.2f} s wall = {n / dt:,.0f} points/s "
              f"({args.threads} torch threads, load average {load:.1f} on {os.cpu_count()} cores); "
              f"{dcpu:.2f} CPU-s = {n / dcpu:,.0f} points per CPU-second")
    first = throughput[args.views[0]]

    out = {"scenes": scene_rows, "real": real_rows, "throughput_points_per_s": first[0],
           "points_per_cpu_second": first[1], "threads": args.threads,
           "throughput_by_views": {str(v): {"points_per_s": a, "points_per_cpu_second": b}
                                   for v, (a, b) in throughput.items()},
           "load_average": load,
           "totals": {k: {n_: {"confusion": v["confusion"].tolist(), "curved": v["curved"],
                               "points_per_s": v["points"] / max(v["seconds"], 1e-9)}
                          for n_, v in t_.items()} for k, t_ in (("scenes", scene_totals), ("real", real_totals or {}))}}
    os.makedirs(os.path.join(REPO, "bench_output"), exist_ok=True)
    with open(os.path.join(REPO, "bench_output", "roof_shape.json"), "w") as fh:
        json.dump(out, fh, indent=2, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
