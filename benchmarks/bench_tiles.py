"""Tiles per minute: 'Reconstruct tiles' (core/tiles.py) over a synthetic scene cut into N x N tiles,
one process after the other and on a Dask LocalCluster of one worker per core; each worker's peak
memory (VmHWM) beside the tile size; CPU seconds per tile beside the wall times (load by other
programs stretches wall times, CPU times hardly), and from them the bound on the speed-up (the serial
run's libraries already use more than one core); and what a 100 km2 city would take on N workers at the measured cost per km2.

Usage: .venv/bin/python benchmarks/bench_tiles.py [--size 1000] [--tiles 4] [--buffer 50] [--quick]
(--quick: a 400 m scene in 4 x 4 tiles, a 25 m buffer). Writes bench_output/tiles.md and .json.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
from run_benchmarks import _import_roofrecon  # noqa: E402  (the checkout as the package roofrecon)

_import_roofrecon()

import numpy as np  # noqa: E402

from roofrecon.core.io.point_cloud_io import write_point_cloud  # noqa: E402
from roofrecon.core.parallel import cores, dask_client_after  # noqa: E402
from roofrecon.core.raster import write_raster  # noqa: E402
from roofrecon.core.synthetic.scene import generate_scene  # noqa: E402
from roofrecon.core.tiles import (TILE_MODULES, TileJob, find_tiles, merged_results, mosaic_constants,  # noqa: E402
                                  reconstruct_tiles)

CITY_KM2 = 100.0


def peak_rss_mb(pid: int = 0) -> float:
    """VmHWM (peak resident memory) of a process, MB (0: this one)."""
    with open(f"/proc/{pid or 'self'}/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def cut_scene(size_m: float, n: int, folder: Path, seed: int = 7):
    """The scene's points as n x n LAZ tiles and its mask; (tile folder, mask path, points)."""
    scene = generate_scene(seed=seed, size_m=size_m)
    cloud = scene.cloud
    lo = cloud.xyz[:, :2].min(axis=0)
    step = size_m / n
    col = np.minimum(((cloud.xyz[:, 0] - lo[0]) // step).astype(int), n - 1)
    row = np.minimum(((cloud.xyz[:, 1] - lo[1]) // step).astype(int), n - 1)
    tiles = folder / "tiles"
    tiles.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        for j in range(n):
            write_point_cloud(str(tiles / f"tile_{i:02d}_{j:02d}.laz"), cloud.subset(np.flatnonzero((col == i) & (row == j))))
    mask = write_raster(str(folder / "mask.tif"), scene.building_mask)
    return str(tiles), mask, len(cloud)


def run(tiles_dir: str, mask: str, buffer_m: float, results: Path, workers: int):
    """One run, timed in wall and CPU seconds: the whole, and the steps of this process that the
    workers wait for: before the tiles (the mosaic's constants, and the cluster's start, which
    overlaps them) and the merge."""
    tiles = tuple(find_tiles([tiles_dir]))
    results.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()

    def constants():
        mosaic = mosaic_constants(tiles, mask, None)
        mosaic_s.append(time.perf_counter() - t0)
        return mosaic

    steps, mosaic_s, worker_mb, worker_cpu = {}, [], [], []
    if workers > 1:
        # the cluster starts while this process measures the constants, as in 'Reconstruct tiles'
        with dask_client_after(constants, workers=workers, preload=TILE_MODULES) as (client, mosaic):
            steps["before the tiles"] = (time.perf_counter() - t0, time.process_time() - c0)
            jobs = [TileJob(k, tiles, str(results), mask, buffer_m, mosaic=mosaic) for k in range(len(tiles))]
            summaries = reconstruct_tiles(jobs, client)
            worker_mb = sorted(client.run(peak_rss_mb).values())
            worker_cpu = list(client.run(time.process_time).values())   # start-up, imports and Dask's own threads too
    else:
        mosaic = constants()
        steps["before the tiles"] = (time.perf_counter() - t0, time.process_time() - c0)
        jobs = [TileJob(k, tiles, str(results), mask, buffer_m, mosaic=mosaic) for k in range(len(tiles))]
        summaries = reconstruct_tiles(jobs)
        worker_mb = [peak_rss_mb()]
    t2, c2 = time.perf_counter(), time.process_time()
    buildings = len(merged_results(jobs)[0])
    steps["merge"] = (time.perf_counter() - t2, time.process_time() - c2)
    wall, main_cpu = time.perf_counter() - t0, time.process_time() - c0
    return dict(workers=workers, wall_s=wall, tiles=len(tiles), tiles_per_min=60.0 * len(tiles) / wall,
                buildings=buildings, failed=sum(s["status"] == "failed" for s in summaries),
                tile_s=[s["seconds"] for s in summaries], tile_cpu_s=[s["cpu_seconds"] for s in summaries],
                main_cpu_s=main_cpu, worker_cpu_s=worker_cpu, steps=steps, mosaic_s=mosaic_s[0], worker_peak_mb=worker_mb,
                load=(load, os.getloadavg()[0]))


def cpu_per_tile(r) -> float:
    """Every CPU second the run took (this process and the workers'), per tile."""
    return (r["main_cpu_s"] + sum(r["worker_cpu_s"])) / r["tiles"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=float, default=1000.0, help="scene side (m)")
    ap.add_argument("--tiles", type=int, default=4, help="tiles per side")
    ap.add_argument("--buffer", type=float, default=50.0, help="buffer (m)")
    ap.add_argument("--workers", type=int, default=cores())
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(REPO / "bench_output"))
    args = ap.parse_args()
    if args.quick:
        args.size, args.tiles, args.buffer = 400.0, 4, 25.0
    with tempfile.TemporaryDirectory(prefix="bench_tiles_") as tmp:
        tmp = Path(tmp)
        tiles_dir, mask, n_points = cut_scene(args.size, args.tiles, tmp)
        serial = run(tiles_dir, mask, args.buffer, tmp / "serial", 1)
        spread = run(tiles_dir, mask, args.buffer, tmp / "cluster", args.workers)
    km2 = (args.size / 1000.0) ** 2
    lines = [f"# Reconstruct tiles: {args.tiles} x {args.tiles} tiles of {args.size / args.tiles:g} m "
             f"({n_points / 1e6:.1f} M points, {km2:g} km2), buffer {args.buffer:g} m, on {cores()} cores", "",
             "| run | wall (s) | tiles/min | speed-up | tile CPU (s/tile) | all CPU (s/tile) | cores used | "
             "load (1 min, start/end) | buildings | failed | peak memory per process (MB) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in (serial, spread):
        lines.append(f"| {r['workers']} worker(s) | {r['wall_s']:.0f} | {r['tiles_per_min']:.2f} | "
                     f"{serial['wall_s'] / r['wall_s']:.2f}x | {np.mean(r['tile_cpu_s']):.2f} | {cpu_per_tile(r):.2f} | "
                     f"{cpu_per_tile(r) * r['tiles'] / r['wall_s']:.2f} | "
                     f"{r['load'][0]:.1f} / {r['load'][1]:.1f} | {r['buildings']} | {r['failed']} | "
                     f"{', '.join(f'{m:.0f}' for m in r['worker_peak_mb'])} |")
    # cores used: CPU over wall seconds; below the workers when other programs take the cores.
    # The serial run's libraries (BLAS, torch, kNN, LAZ decompression) already use more than one core
    # at times, so N workers that take no less CPU than it cannot beat N / (cores it used): the bound.
    alone = sum(c for _, c in spread["steps"].values())
    serial_cores = cpu_per_tile(serial) * serial["tiles"] / serial["wall_s"]
    lines += ["", "Steps of this process the workers wait for, wall / CPU (s): "
              + "; ".join(f"{k} {w:.1f} / {c:.1f}" for k, (w, c) in spread["steps"].items())
              + f" (of which the mosaic's constants {spread['mosaic_s']:.1f} s wall)",
              f"CPU efficiency (serial CPU per tile over the cluster's): {cpu_per_tile(serial) / cpu_per_tile(spread):.2f}; "
              f"bound on the speed-up ({spread['workers']} workers taking the serial run's CPU, which used "
              f"{serial_cores:.2f} cores): {spread['workers'] / serial_cores:.2f}x; with this run's CPU and its "
              f"{alone:.1f} s alone in this process: "
              f"{serial['wall_s'] / (alone + (cpu_per_tile(spread) * spread['tiles'] - alone) / spread['workers']):.2f}x"]
    per_km2 = spread["wall_s"] / km2 * spread["workers"]       # worker-seconds per km2
    lines += ["", f"A {CITY_KM2:g} km2 city at {per_km2:.0f} worker-seconds per km2 (this run's tiles and buffer):", "",
              "| workers | hours |", "|---|---|"]
    lines += [f"| {n} | {CITY_KM2 * per_km2 / n / 3600:.1f} |" for n in (2, 8, 32, 128)]
    text = "\n".join(lines)
    print(text)
    os.makedirs(args.out, exist_ok=True)
    Path(args.out, "tiles.md").write_text(text + "\n")
    Path(args.out, "tiles.json").write_text(json.dumps(dict(args=vars(args), serial=serial, cluster=spread), indent=1))


if __name__ == "__main__":
    main()
