"""How often stages 7-8 give a closed LoD2.2 model, over many RANSAC seeds and small perturbations.

    PROJ_DATA=/usr/share/proj .venv/bin/python benchmarks/bench_model_robustness.py
        [--seeds 101-110] [--jitter 0,0.002] [--scenes 0-5] [--size 300] [--only synthetic|lidar]

RANSAC is chaotic in the last bits of its input: another seed, a millimetre of noise, or another
platform's numpy (QGIS 3.40's numpy 2 beside 3.22's numpy 1) gives other primitives, so a roof
topology that closes once may not the next time. Each building is counted once per run:
- lidar (../shared/data): every tile, every seed in --seeds, every jitter in --jitter (metres of
  Gaussian noise added to x, y, z);
- synthetic: held-out scenes --scenes of --size metres, raw points and points smoothed as the pipeline
  does, RANSAC primitives with the bench seed.
"LoD2.2 share" is the share of building runs modelled at LoD2.2 (status "ok"); the reasons of the
others are tallied ("no roof primitives" is a building too small or flat-noisy for RANSAC, not a
failure of the model builder). Prints a Markdown table; writes bench_output/model_robustness.json.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import time
from collections import Counter

import numpy as np

import bench_models
from bench_models import REPO, LIDAR


def _ranges(text: str, cast=int) -> list:
    """'101-110' or '0,2,5' (or both mixed) as a list."""
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-") if cast is int else (part, "", "")
        out += list(range(int(a), int(b) + 1)) if b else [cast(a)]
    return out


def tally(models) -> Counter:
    """Model statuses, with each non-ok model's reason (numbers stripped) under its own key."""
    c = Counter(m.status for m in models)
    for m in models:
        if m.status != "ok":
            c["reason: " + re.sub(r"(?<![\w.])\d+(\.\d+)?(?![\w.])", "#", m.reason or "(none)")] += 1
    return c


def lidar_runs(seeds, jitters) -> dict:
    from roofrecon.core.io.point_cloud_io import read_point_cloud

    data = os.path.join(os.path.dirname(REPO), "shared", "data")
    out = {}
    for name, laz, _ in LIDAR:
        if not os.path.isfile(os.path.join(data, laz)):
            continue
        cloud = read_point_cloud(os.path.join(data, laz), require_crs=False)
        dtm, cid = bench_models._lidar_inputs(cloud)
        shape = np.ones(len(cloud), np.uint8)
        counts, t = Counter(), time.perf_counter()
        for jitter in jitters:
            for seed in seeds:
                xyz = cloud.xyz + np.random.default_rng(seed).normal(0.0, jitter, cloud.xyz.shape) if jitter else cloud.xyz
                counts += tally(bench_models.primitives_and_models(xyz, cloud.rgb, cid, shape, dtm, seed)[0].models)
                counts["runs"] += 1
        counts["seconds"] = round(time.perf_counter() - t)
        out[name] = counts
    return out


def synthetic_runs(scenes, size_m, seed) -> dict:
    from roofrecon.core.synthetic.scene import TRUTH_BUILDING_ID, TRUTH_ROOF_SHAPE, generate_scene

    out = {"synthetic, raw points": Counter(), "synthetic, smoothed points (as the pipeline)": Counter()}
    for s in scenes:
        scene = generate_scene(seed=s, size_m=size_m, density_per_m2=6.0, noise_rms_m=0.4)
        cloud = scene.cloud
        cid = cloud.extra[TRUTH_BUILDING_ID].astype(np.int32)
        shape = cloud.extra[TRUTH_ROOF_SHAPE].astype(np.uint8)
        for name, xyz in zip(out, (cloud.xyz, bench_models.smoothed_as_the_pipeline(cloud.xyz, cid))):
            out[name] += tally(bench_models.primitives_and_models(xyz, cloud.rgb, cid, shape, scene.truth_dtm,
                                                                  seed)[0].models)
            out[name]["runs"] += 1
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="101-110", help="RANSAC seeds for the lidar tiles")
    ap.add_argument("--jitter", default="0,0.002", help="metres of noise added to the lidar points")
    ap.add_argument("--scenes", default="0-5", help="held-out synthetic scene seeds")
    ap.add_argument("--size", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=101, help="RANSAC seed for the synthetic scenes")
    ap.add_argument("--only", choices=("synthetic", "lidar"), default=None)
    args = ap.parse_args()
    rows = {}
    if args.only != "synthetic":
        rows.update(lidar_runs(_ranges(args.seeds), _ranges(args.jitter, float)))
    if args.only != "lidar":
        rows.update(synthetic_runs(_ranges(args.scenes), args.size, args.seed))
    print("| data | runs | building runs | LoD2.2 share | fallback | failed | reasons of the others |")
    print("|---|---|---|---|---|---|---|")
    for name, c in rows.items():
        total = c["ok"] + c["fallback"] + c["failed"]
        reasons = "; ".join(f"{k[8:]} ({n})" for k, n in c.most_common() if k.startswith("reason: "))
        print(f"| {name} | {c['runs']} | {total} | {c['ok'] / max(total, 1):.3f} | {c['fallback']} | {c['failed']} "
              f"| {reasons or '-'} |")
    os.makedirs(os.path.join(REPO, "bench_output"), exist_ok=True)
    with open(os.path.join(REPO, "bench_output", "model_robustness.json"), "w") as f:
        json.dump({k: dict(v) for k, v in rows.items()}, f, indent=1)


if __name__ == "__main__":
    main()
