"""Robustness benchmark (issue 20): scene kinds x satellite noise models through the core pipeline.

    PROJ_DATA=/usr/share/proj .venv/bin/python benchmarks/bench_robustness.py [--quick] [--size 180]
        [--seed 20] [--buildings N] [--kinds residential stadium] [--noise-models sharp smooth] [--lidar]
        [--model path/to/roof_shape.pt]

Each cell is one synthetic scene (core/synthetic/scene.py, the given kind and noise model; the same
layout for every noise model of a kind) run by benchmarks/stage_runner.py run_pipeline with its
imperfect input mask, scored against the scene's truth:
- per-point roof shape accuracy and recall per class (flat, sloped, cylindrical, spherical) of the
  output's labels (a point on a primitive takes its primitive's shape), and in brackets the network's
  accuracy alone (before primitive fitting's geometric evidence);
- roof planes completeness / correctness, ISPRS style (core/evaluation/segmentation_quality.py: a true
  plane is found when one primitive holds at least half of its points and at least half of that
  primitive's points are its own), over the buildings of the input mask;
- 2D / 3D IoU of the rendered models (core/evaluation/metrics.py) beside the LoD1-from-mask floor of the
  same scene (a flat block at the median point height of each input mask component), and z68;
- pitched roofs (shed, gable, hip, multi-plane) modelled as curved and curved roofs (vault, dome)
  modelled as planes: most of the building's points on a curved / planar primitive;
- the worst cell of every figure, the mean, and the mean over the held-out noise models
  (core/synthetic/noise_models.py HELD_OUT_PRESETS: never used to train or tune anything).
--lidar adds the real lidar of ../shared/data degraded with each noise model (no plane truth there).
Prints a Markdown table; writes bench_output/bench_robustness.md and .json (--out to change).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import Dict, List, Optional

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO, ".build", "plugins"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
if not os.path.exists(os.path.join(REPO, ".build", "plugins", "roofrecon")):
    os.makedirs(os.path.join(REPO, ".build", "plugins"), exist_ok=True)
    os.symlink(REPO, os.path.join(REPO, ".build", "plugins", "roofrecon"))

from roofrecon.core.evaluation.metrics import evaluate_reconstruction, roof_shape_accuracy  # noqa: E402
from roofrecon.core.evaluation.rasterize import rasterize_models  # noqa: E402
from roofrecon.core.evaluation.segmentation_quality import segmentation_quality  # noqa: E402
from roofrecon.core.point_cloud import CLUSTER_ID, PRIMITIVE_ID, ROOF_SHAPES  # noqa: E402
from roofrecon.core.primitives.types import PLANE  # noqa: E402
from roofrecon.core.synthetic.noise_models import HELD_OUT_PRESETS, PRESETS  # noqa: E402
from roofrecon.core.synthetic.scene import (TRUTH_BUILDING_ID, TRUTH_PLANE_ID, TRUTH_ROOF_SHAPE,  # noqa: E402
                                            generate_scene)
from stage_runner import run_pipeline  # noqa: E402

KINDS = ("residential", "downtown", "stadium", "domes", "mixed")
NOISE_MODELS = ("sharp", "rough", "smooth", "pleiades") + HELD_OUT_PRESETS
QUICK_KINDS = ("residential", "domes")
QUICK_NOISE_MODELS = ("sharp", HELD_OUT_PRESETS[0])
PITCHED_KINDS = ("shed", "gable", "hip", "multi_plane")
CURVED_KINDS = ("vault", "dome")
MIN_PLANE_POINTS = 10        # true planes with fewer points are not scored (a sliver of a hip end)
MAJORITY_SHARE = 0.5         # a building is "modelled curved" when more of its points than this are
CELL_M = 0.5                 # the truth rasters' cell
# figures in [0, 1] where higher is better; z68 in metres, lower is better
FRACTIONS = ("shape_accuracy", "network_shape_accuracy") + tuple(f"recall_{s}" for s in ROOF_SHAPES) + (
    "planes_completeness", "planes_correctness", "iou_2d", "iou_2d_lod1_floor", "iou_3d", "iou_3d_lod1_floor")
TARGETS = {"shape_accuracy": 0.92, **{f"recall_{s}": 0.90 for s in ROOF_SHAPES},
           "planes_completeness": 0.92, "planes_correctness": 0.92}
TARGET_IOU_3D_ABOVE_FLOOR = 0.10
TARGET_Z68_M = 0.5


def lod1_floor(cloud_xyz: np.ndarray, input_mask, dtm: np.ndarray):
    """DSM and mask of flat blocks at the median height of the points over each input mask component."""
    from scipy import ndimage

    labels, n = ndimage.label(input_mask.array > 0)
    row, col, inside = input_mask.cell_index(cloud_xyz[:, :2])
    lab = np.where(inside, labels[row, col], 0)
    on = lab > 0
    median = np.full(n + 1, np.nan)
    if on.any():
        order = np.lexsort((cloud_xyz[on, 2], lab[on]))
        z_sorted, l_sorted = cloud_xyz[on, 2][order], lab[on][order]
        ids, start, count = np.unique(l_sorted, return_index=True, return_counts=True)
        median[ids] = z_sorted[start + (count - 1) // 2]
    block = median[labels]
    mask = (labels > 0) & np.isfinite(block)
    return np.where(mask, block, dtm), mask


def on_curved_primitive(primitive_id: np.ndarray, primitives) -> np.ndarray:
    """Per point (primitive ids >= 0), whether its primitive is a cylinder or a sphere."""
    size = max([p.primitive_id for p in primitives] + [int(primitive_id.max(initial=-1))]) + 1
    curved_of = np.zeros(size, bool)
    curved_of[[p.primitive_id for p in primitives]] = [p.kind != PLANE for p in primitives]
    return curved_of[primitive_id]


def curved_vs_planar(truth_bid: np.ndarray, primitive_id: np.ndarray, primitives, buildings) -> dict:
    """Counts of pitched roofs modelled curved and curved roofs modelled planar (most of the
    building's points on primitives of the other family; points without a primitive do not vote)."""
    fitted = primitive_id >= 0
    curved = on_curved_primitive(primitive_id[fitted], primitives)
    bid = truth_bid[fitted]
    n_bld = max([b.building_id for b in buildings], default=-1) + 2
    on_curved = np.bincount(bid + 1, weights=curved, minlength=n_bld)
    on_any = np.bincount(bid + 1, minlength=n_bld)
    share = np.where(on_any > 0, on_curved / np.maximum(on_any, 1), np.nan)
    out = {"pitched": 0, "pitched_as_curved": 0, "curved": 0, "curved_as_planar": 0}
    for b in buildings:  # a dozen buildings: per-building bookkeeping, not per point
        s = share[b.building_id + 1]
        if b.roof_kind in PITCHED_KINDS:
            out["pitched"] += 1
            out["pitched_as_curved"] += int(np.isfinite(s) and s > MAJORITY_SHARE)
        elif b.roof_kind in CURVED_KINDS:
            out["curved"] += 1
            out["curved_as_planar"] += int(np.isfinite(s) and s <= MAJORITY_SHARE)
    return out


def reconstruction_scores(result, truth_dsm, truth_dtm, truth_mask, cloud_xyz, input_mask) -> dict:
    """2D / 3D IoU and z68 of the models, and the IoUs of the LoD1-from-mask floor."""
    dtm = truth_dtm.array.astype(np.float64)
    dsm, mask, _ = rasterize_models(result.triangles, truth_dsm.transform, truth_dsm.shape, fill=dtm)
    s = evaluate_reconstruction(truth_dsm.array, dtm, truth_mask.array > 0, dsm, mask, CELL_M)
    floor_dsm, floor_mask = lod1_floor(cloud_xyz, input_mask, dtm)
    f = evaluate_reconstruction(truth_dsm.array, dtm, truth_mask.array > 0, floor_dsm, floor_mask, CELL_M)
    figures = {"iou_2d": s.iou_2d, "iou_3d": s.iou_3d, "z68_m": s.height_error_68_m,
               "iou_2d_lod1_floor": f.iou_2d, "iou_3d_lod1_floor": f.iou_3d, "z68_lod1_floor_m": f.height_error_68_m}
    return {k: float(v) if np.isfinite(v) else None for k, v in figures.items()}


def shape_scores(result) -> dict:
    out = {"shape_accuracy": None, **{f"recall_{s}": None for s in ROOF_SHAPES}}
    if result.roof_shape is None or result.truth_shape is None:
        return out
    accuracy, recall, _ = roof_shape_accuracy(result.truth_shape, result.roof_shape)
    out["shape_accuracy"] = float(accuracy) if np.isfinite(accuracy) else None
    out.update({f"recall_{s}": (float(r) if np.isfinite(r) else None) for s, r in zip(ROOF_SHAPES, recall)})
    if getattr(result, "network_roof_shape", None) is not None:  # the network alone, before the fit's evidence
        net, _, _ = roof_shape_accuracy(result.truth_shape, result.network_roof_shape)
        out["network_shape_accuracy"] = float(net) if np.isfinite(net) else None
    return out


def primitive_labels(result):
    """(index of the input's building points, their primitive ids, the primitives) of a pipeline
    result, or (None, None, []) when primitives were not fitted."""
    state = getattr(result, "state", None)
    if state is not None and PRIMITIVE_ID in state.cloud.extra:
        ids = state.cloud.extra[CLUSTER_ID]
        index = np.flatnonzero(ids[:state.n_input] >= 0)
        return index, state.cloud.extra[PRIMITIVE_ID][index].astype(np.int64), state.primitives
    if getattr(result, "primitive_id", None) is not None:
        return result.point_index, result.primitive_id.astype(np.int64), result.primitives
    return None, None, []


def synthetic_cell(kind: str, noise: str, size_m: float, seed: int, n_buildings: Optional[int] = None,
                   roof_models: Optional[dict] = None) -> dict:
    scene = generate_scene(seed=seed, size_m=size_m, noise_model=noise, kind=kind, n_buildings=n_buildings)
    cloud = scene.cloud
    t0 = time.perf_counter()
    row = {"scene": f"{kind}, {noise}", "kind": kind, "noise_model": noise,
           "held_out": noise in HELD_OUT_PRESETS, "points": len(cloud), "buildings": len(scene.buildings)}
    result = _pipeline_or_failure(row, cloud, scene.building_mask, seed, roof_models)
    row["seconds"] = time.perf_counter() - t0
    if result is None:
        return row
    row.update(shape_scores(result))
    bid = cloud.extra[TRUTH_BUILDING_ID]
    true_plane = np.where(bid == scene.mask_errors.get("missed_building_id", -2), -1, cloud.extra[TRUTH_PLANE_ID])
    fitted = np.full(len(cloud), -1, np.int64)
    index, pid, primitives = primitive_labels(result)
    if index is not None:
        fitted[index] = pid
        q = segmentation_quality(true_plane, fitted, min_true_points=MIN_PLANE_POINTS, ignore_unlabelled=True)
        row.update(planes_completeness=q.completeness, planes_correctness=q.correctness,
                   planes_true=q.n_true, planes_fitted=q.n_fitted)
        row.update(curved_vs_planar(bid[index], pid, primitives, scene.buildings))
    else:
        row.update(planes_completeness=None, planes_correctness=None)
    row.update(reconstruction_scores(result, scene.truth_dsm, scene.truth_dtm, scene.truth_mask, cloud.xyz,
                                     scene.building_mask))
    return row


def lidar_cells(noise_models, seed: int, roof_models: Optional[dict] = None) -> List[dict]:
    """The real lidar samples degraded with each noise model (reference from the lidar itself)."""
    from lidar_reference import lidar_scenes, shared_data_folder

    folder = shared_data_folder(REPO)
    rows = []
    for noise in noise_models if folder else ():
        for scene in lidar_scenes(folder, seed, noise_model=noise):
            t0 = time.perf_counter()
            row = {"scene": f"{scene.name}, {noise}", "kind": "lidar: " + scene.name, "noise_model": noise,
                   "held_out": noise in HELD_OUT_PRESETS, "points": len(scene.cloud),
                   "planes_completeness": None, "planes_correctness": None}
            result = _pipeline_or_failure(row, scene.cloud, scene.input_mask, seed, roof_models)
            row["seconds"] = time.perf_counter() - t0
            rows.append(row)
            if result is None:
                continue
            row.update(shape_scores(result))
            row.update(reconstruction_scores(result, scene.truth_dsm, scene.truth_dtm, scene.truth_mask,
                                             scene.cloud.xyz, scene.input_mask))
            row.update(lidar_buildings_curved(result))
    return rows


def lidar_buildings_curved(result) -> dict:
    """The lidar samples' roofs are gables, hips, sheds and flat roofs (no vault or dome): how many of
    the buildings found (clusters) are modelled curved, most of their fitted points on curved primitives."""
    index, pid, primitives = primitive_labels(result)
    if index is None:
        return {}
    cluster = result.state.cloud.extra[CLUSTER_ID][index].astype(np.int64)
    fitted = pid >= 0
    curved = on_curved_primitive(pid[fitted], primitives)
    ids, inverse = np.unique(cluster[fitted], return_inverse=True)
    share = np.bincount(inverse, weights=curved, minlength=len(ids)) / np.maximum(np.bincount(inverse), 1)
    return {"pitched": int(len(np.unique(cluster))), "pitched_as_curved": int(np.sum(share > MAJORITY_SHARE))}


def _pipeline_or_failure(row: dict, cloud, mask, seed: int, roof_models: Optional[dict] = None):
    """run_pipeline's result, or None with the error in row["failed"]: a cell where the pipeline
    fails is a finding of the benchmark, not the end of it."""
    try:
        return run_pipeline(cloud, mask, seed, roof_models)
    except Exception as exc:  # any stage's error: reported per cell
        row["failed"] = f"{type(exc).__name__}: {exc}"[:300]
        print(f"{row['scene']}: pipeline failed: {row['failed']}", flush=True)
        return None


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def summary(rows: List[dict]) -> dict:
    """Worst cell (and its name) and mean of every figure; the mean over held-out cells; cells missing
    a target."""
    keys = FRACTIONS + ("z68_m",)
    worst, mean, held = {}, {}, {}
    for k in keys:
        cells = [(r[k], r["scene"]) for r in rows if _finite(r.get(k))]
        if not cells:
            continue
        pick = max if k == "z68_m" else min
        value, name = pick(cells, key=lambda c: c[0])
        worst[k] = {"value": value, "cell": name}
        mean[k] = float(np.mean([v for v, _ in cells]))
        h = [r[k] for r in rows if r["held_out"] and _finite(r.get(k))]
        if h:
            held[k] = float(np.mean(h))
    missed = []
    for r in rows:
        short = [k for k, t in TARGETS.items() if _finite(r.get(k)) and r[k] < t]
        if _finite(r.get("iou_3d")) and _finite(r.get("iou_3d_lod1_floor")) and \
                r["iou_3d"] < r["iou_3d_lod1_floor"] + TARGET_IOU_3D_ABOVE_FLOOR:
            short.append("iou_3d")
        if _finite(r.get("z68_m")) and r["z68_m"] > TARGET_Z68_M:
            short.append("z68_m")
        if "failed" in r:
            short.append("pipeline failed")
        if short:
            missed.append({"cell": r["scene"], "below_target": short})
    return {"worst": worst, "mean": mean, "mean_held_out": held, "cells_below_target": missed}


def _f(v, digits=2) -> str:
    return f"{v:.{digits}f}" if _finite(v) else "-"


COLUMNS = ("cell", "held out", "shape acc (network)", "recall flat/sloped/cyl/sph", "planes compl/corr",
           "IoU 2D (floor)", "IoU 3D (floor)", "z68 m", "pitched->curved", "curved->planar", "s")


def table_row(r: dict) -> list:
    recall = "/".join(_f(r.get(f"recall_{s}")) for s in ROOF_SHAPES)
    pitched = f"{r['pitched_as_curved']}/{r['pitched']}" if "pitched" in r else "-"
    curved = f"{r['curved_as_planar']}/{r['curved']}" if "curved" in r else "-"
    if "failed" in r:
        return [r["scene"], "HELD OUT" if r["held_out"] else "", "pipeline failed: " + r["failed"][:80]] + \
            [""] * (len(COLUMNS) - 4) + [_f(r.get("seconds"), 0)]
    return [r["scene"], "HELD OUT" if r["held_out"] else "",
            f"{_f(r.get('shape_accuracy'))} ({_f(r.get('network_shape_accuracy'))})", recall,
            f"{_f(r.get('planes_completeness'))}/{_f(r.get('planes_correctness'))}",
            f"{_f(r.get('iou_2d'))} ({_f(r.get('iou_2d_lod1_floor'))})",
            f"{_f(r.get('iou_3d'))} ({_f(r.get('iou_3d_lod1_floor'))})", _f(r.get("z68_m")), pitched, curved,
            _f(r.get("seconds"), 0)]


def markdown(rows: List[dict], summ: dict, command: str) -> str:
    lines = [f"Command: `{command}`", "", "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(table_row(r)) + " |" for r in rows]
    lines += ["", "| figure | worst | worst cell | mean | mean held out |", "|---|---|---|---|---|"]
    for k, w in summ["worst"].items():
        lines.append(f"| {k} | {_f(w['value'])} | {w['cell']} | {_f(summ['mean'].get(k))} | "
                     f"{_f(summ['mean_held_out'].get(k))} |")
    failed = [r["scene"] for r in rows if "failed" in r]
    lines += ["", f"Held-out noise models (never used to train or tune): {', '.join(HELD_OUT_PRESETS)}.",
              f"Cells where the pipeline failed: {', '.join(failed) if failed else 'none'}.",
              f"Cells below a target of issue 20: {len(summ['cells_below_target'])} of {len(rows)}."]
    return "\n".join(lines) + "\n"


def run(kinds, noise_models, size_m: float, seed: int, lidar: bool = False,
        out_dir: Optional[str] = None, command: str = "", n_buildings: Optional[int] = None,
        model_path: Optional[str] = None) -> Dict:
    for name in noise_models:
        if name not in PRESETS:
            raise SystemExit(f"unknown noise model {name!r}; presets: {', '.join(PRESETS)}")
    roof_models = None
    if model_path:  # one model for every cell, loaded once
        from roofrecon.core.roof_shape import load_roof_shape_model
        roof_models = {os.path.basename(model_path): load_roof_shape_model(model_path)}
    rows = []
    for kind in kinds:
        for noise in noise_models:
            rows.append(synthetic_cell(kind, noise, size_m, seed, n_buildings, roof_models))
            print(" | ".join(table_row(rows[-1])), flush=True)
    if lidar:
        rows += lidar_cells(noise_models, seed, roof_models)
    summ = summary(rows)
    report = {"command": command, "size_m": size_m, "seed": seed, "model": model_path or "shipped", "held_out_noise_models": list(HELD_OUT_PRESETS),
              "cells": rows, **summ}
    text = markdown(rows, summ, command)
    out_dir = out_dir or os.path.join(REPO, "bench_output")
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "bench_robustness.md"), "w", encoding="utf-8") as f:
        f.write(text)
    with open(os.path.join(out_dir, "bench_robustness.json"), "w", encoding="utf-8") as f:
        json.dump(report, f, indent=2, default=lambda v: v.item() if hasattr(v, "item") else str(v))
    print(text)
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="100 m scenes, 2 kinds x 2 noise models")
    ap.add_argument("--size", type=float, default=None, help="scene size in m (default 180, quick 100)")
    ap.add_argument("--buildings", type=int, default=None, help="buildings per scene (default: by size)")
    ap.add_argument("--seed", type=int, default=20, help="scene and pipeline seed (benchmarks hold out 0-99)")
    ap.add_argument("--kinds", nargs="*", default=None)
    ap.add_argument("--noise-models", nargs="*", default=None)
    ap.add_argument("--lidar", action="store_true", help="also the degraded lidar of ../shared/data")
    ap.add_argument("--out", default=None, help="output folder (default bench_output/)")
    ap.add_argument("--model", default=None, help="roof shape model (.pt; default: the shipped one)")
    args = ap.parse_args(argv)
    kinds = args.kinds or (QUICK_KINDS if args.quick else KINDS)
    noise = args.noise_models or (QUICK_NOISE_MODELS if args.quick else NOISE_MODELS)
    size = args.size or (100.0 if args.quick else 180.0)
    command = "benchmarks/bench_robustness.py " + " ".join(argv if argv is not None else sys.argv[1:])
    run(kinds, noise, size, args.seed, args.lidar, args.out, command.strip(), args.buildings, args.model)
    return 0


if __name__ == "__main__":
    sys.exit(main())
