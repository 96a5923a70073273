"""How satellite-like are the synthetic scene and degraded lidar? Prints a Markdown table.

Compares, with the real Pleiades figures of ../shared/data/README.md:
density, share of empty 1 m and 0.5 m cells, and the spread of points about a local best-fit
plane (RMS distance of the neighbours within 1.5 m, 3D ball, to their PCA plane; median and
90th percentile over a sample of points).

    PROJ_DATA=/usr/share/proj .venv/bin/python benchmarks/scene_statistics.py [--quick] [--presets]

--presets: one row per noise model preset (core/synthetic/noise_models.py), on the synthetic scene
and on the IGN lidar degraded with it, with the targets each preset is calibrated to.
Writes bench_output/scene_statistics.json.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data"
sys.path.insert(0, str(REPO / ".build" / "plugins"))
if not (REPO / ".build" / "plugins" / "roofrecon").exists():
    (REPO / ".build" / "plugins").mkdir(parents=True, exist_ok=True)
    (REPO / ".build" / "plugins" / "roofrecon").symlink_to(REPO, target_is_directory=True)

from roofrecon.core.synthetic.satellite_noise import degrade_to_satellite  # noqa: E402
from roofrecon.core.synthetic.scene import generate_scene  # noqa: E402

# What each preset is made to hit (issue 20): density, empty 1 m cells, roughness median / p90.
PRESET_TARGETS = {"sharp": {"density_per_m2": 7.0}, "rough": {"density_per_m2": 3.5},
                  "smooth": {"density_per_m2": 4.8, "empty_1m": 0.08, "spread_median_m": 0.08,
                             "spread_p90_m": 0.12},
                  "pleiades": {"density_per_m2": 3.8, "empty_1m": 0.03, "spread_median_m": 0.20,
                               "spread_p90_m": 0.30},
                  "legacy": {"density_per_m2": 6.0, "spread_median_m": 0.27, "spread_p90_m": 0.41}}
REAL = {"density_per_m2": 3.8, "empty_1m": 0.03, "empty_05m": 0.19,
        "spread_median_m": 0.26, "spread_p90_m": 0.43}


def empty_share(xy: np.ndarray, cell_m: float, footprint_xy: np.ndarray) -> float:
    """Share of the cells covered by `footprint_xy` (the area surveyed) that hold none of `xy`."""
    origin = footprint_xy.min(axis=0)

    def keys(p):
        ij = np.floor((p - origin) / cell_m).astype(np.int64)
        return ij[:, 0] * 1_000_003 + ij[:, 1]

    area = np.unique(keys(footprint_xy))
    hit = np.isin(area, np.unique(keys(xy)))
    return float(1.0 - hit.mean())


def plane_spread(xyz: np.ndarray, radius_m: float = 1.5, sample: int = 20000, seed: int = 0):
    """Median and 90th percentile of the RMS distance to the local best-fit plane."""
    local = xyz - xyz.mean(axis=0)
    tree = cKDTree(local)
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(local), min(sample, len(local)), replace=False)
    dist, nb = tree.query(local[idx], k=96, distance_upper_bound=radius_m)
    ok = np.isfinite(dist)
    nb = np.where(ok, nb, 0)
    pts = local[nb]
    w = ok[..., None].astype(float)
    count = w.sum(axis=1)
    mean = (pts * w).sum(axis=1) / count
    d = (pts - mean[:, None]) * w
    cov = np.einsum("nki,nkj->nij", d, d) / count[..., None]
    evals = np.linalg.eigvalsh(cov)
    spread = np.sqrt(np.maximum(evals[:, 0], 0.0))[count[:, 0] >= 6]
    return float(np.median(spread)), float(np.percentile(spread, 90))


def statistics(xyz: np.ndarray, area_m2: float, footprint_xy: np.ndarray) -> dict:
    med, p90 = plane_spread(xyz)
    return {"points": int(len(xyz)), "density_per_m2": len(xyz) / area_m2,
            "empty_1m": empty_share(xyz[:, :2], 1.0, footprint_xy),
            "empty_05m": empty_share(xyz[:, :2], 0.5, footprint_xy),
            "spread_median_m": med, "spread_p90_m": p90}


def tile_corners(size_m: float, origin) -> np.ndarray:
    """Every 0.25 m grid point of the tile: 'the surveyed area' for the empty-cell shares."""
    g = (np.arange(int(size_m / 0.25)) + 0.5) * 0.25
    x, y = np.meshgrid(g, g)
    return np.column_stack([x.ravel() + origin[0], y.ravel() + origin[1]])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="150 m scenes instead of 300 m")
    ap.add_argument("--presets", action="store_true", help="one row per noise model preset")
    args = ap.parse_args()
    size = 150.0 if args.quick else 300.0
    from roofrecon.core.synthetic.scene import SCENE_ORIGIN

    rows = {"real Pleiades (README)": dict(REAL)}
    timings = {}
    if args.presets:
        rows.update(preset_rows(size, SCENE_ORIGIN))
        print_table(rows, timings, "scene_statistics_presets.json")
        return
    for density in (6.0, 3.8):
        t = time.perf_counter()
        scene = generate_scene(seed=0, size_m=size, density_per_m2=density)
        timings[f"generate_scene {size:.0f} m at {density}"] = time.perf_counter() - t
        rows[f"synthetic {size:.0f} m, {density} pts/m2"] = statistics(
            scene.cloud.xyz, size * size, tile_corners(size, SCENE_ORIGIN))
    ign = sorted((SHARED / "ign_lidarhd_rgb").glob("*.laz"))
    if ign:
        from roofrecon.core.io.point_cloud_io import read_point_cloud

        cloud = read_point_cloud(str(ign[0]))
        footprint = cloud.xyz[:, :2]
        ij = np.unique(np.floor(footprint - footprint.min(axis=0)).astype(np.int64), axis=0)
        area = float(len(ij))
        rows["IGN LiDAR HD raw"] = statistics(cloud.xyz, area, footprint)
        for density in (6.0, 3.8):
            t = time.perf_counter()
            sat = degrade_to_satellite(cloud, seed=0, density_per_m2=density)
            timings[f"degrade_to_satellite IGN at {density}"] = time.perf_counter() - t
            rows[f"IGN degraded, {density} pts/m2"] = statistics(sat.xyz, area, footprint)
    print_table(rows, timings, "scene_statistics.json")


def preset_rows(size: float, origin) -> dict:
    """Statistics of every preset's synthetic scene (seed 0) and of the IGN lidar degraded with it."""
    from roofrecon.core.synthetic.noise_models import PRESETS, degrade_with_noise_model

    rows = {}
    ign = sorted((SHARED / "ign_lidarhd_rgb").glob("*.laz"))
    cloud = None
    if ign:
        from roofrecon.core.io.point_cloud_io import read_point_cloud

        cloud = read_point_cloud(str(ign[0]))
        footprint = cloud.xyz[:, :2]
        area = float(len(np.unique(np.floor(footprint - footprint.min(axis=0)).astype(np.int64), axis=0)))
    for name in PRESETS:
        if name in PRESET_TARGETS:
            rows[f"target {name}"] = dict(PRESET_TARGETS[name])
        scene = generate_scene(seed=0, size_m=size, noise_model=name)
        rows[f"{name}, synthetic {size:.0f} m"] = statistics(scene.cloud.xyz, size * size, tile_corners(size, origin))
        if cloud is not None:
            sat = degrade_with_noise_model(cloud, name, seed=0)
            rows[f"{name}, IGN lidar degraded"] = statistics(sat.xyz, area, footprint)
    return rows


def print_table(rows: dict, timings: dict, json_name: str) -> None:
    cols = [("density_per_m2", "density (pts/m2)", "{:.2f}"), ("empty_1m", "empty 1 m cells", "{:.1%}"),
            ("empty_05m", "empty 0.5 m cells", "{:.1%}"), ("spread_median_m", "plane spread median (m)", "{:.3f}"),
            ("spread_p90_m", "plane spread p90 (m)", "{:.3f}")]
    print("| cloud | " + " | ".join(c[1] for c in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for name, r in rows.items():
        print(f"| {name} | " + " | ".join(fmt.format(r[k]) if k in r else "" for k, _, fmt in cols) + " |")
    print()
    for name, seconds in timings.items():
        print(f"- {name}: {seconds:.2f} s")
    out = REPO / "bench_output"
    out.mkdir(exist_ok=True)
    (out / json_name).write_text(json.dumps({"rows": rows, "timings_s": timings}, indent=2))


if __name__ == "__main__":
    main()
