"""End-to-end benchmark: the paper's tables, side by side with the paper's numbers.

Runs the whole core pipeline on fixed held-out seeds of the synthetic satellite scene and on the
real lidar of ../shared/data made satellite-like (reference = the original lidar), renders the
models on the reference grid and scores them as the paper's section 5 does. Prints Markdown tables
(roof-shape accuracy per scene; comp/corr/IoU 2D and 3D per scene; time and peak memory per stage
at three tile sizes) and writes them with a JSON copy and one HTML report per scene to bench_output/.

Usage: .venv/bin/python benchmarks/run_benchmarks.py [--quick] [--seeds 0 1 2] [--sizes 150 200 300]
       [--no-real] [--out bench_output]          (make bench runs it with the defaults)
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PLUGINS = REPO / ".build" / "plugins"


def _import_roofrecon():
    """The checkout as the package `roofrecon`, whatever its folder is called (as tests/conftest.py)."""
    PLUGINS.mkdir(parents=True, exist_ok=True)
    link = PLUGINS / "roofrecon"
    if not link.exists():
        link.symlink_to(REPO, target_is_directory=True)
    sys.path[:] = [p for p in sys.path if p not in ("", ".") and Path(p).resolve() != REPO]
    sys.path.insert(0, str(PLUGINS))
    sys.path.insert(0, str(REPO / "benchmarks"))
    os.environ.setdefault("PROJ_DATA", "/usr/share/proj")


_import_roofrecon()

import numpy as np  # noqa: E402

from roofrecon.core.evaluation.metrics import evaluate_reconstruction  # noqa: E402
from roofrecon.core.evaluation.report import PAPER_SCORES, write_evaluation_report  # noqa: E402
from roofrecon.core.evaluation.rasterize import rasterize_models  # noqa: E402
from roofrecon.core.roof_shape import load_roof_shape_model  # noqa: E402
from roofrecon.core.synthetic.scene import generate_scene  # noqa: E402
from stage_runner import StageLog, run_pipeline  # noqa: E402

SCORE_KEYS = ("comp_2d", "corr_2d", "iou_2d", "comp_3d", "corr_3d", "iou_3d")
PAPER_SHAPE_ACCURACY = {"AOI1": (10.5, 89.7), "AOI2": (13.1, 91.6), "AOI3": (62.8, 57.8),
                        "AOI4": (61.2, 93.0), "Ave": (36.9, 83.0)}   # (standard shape, synthesized) %
ROOF_MODELS = (("synthesized", "roof_shape.pt"), ("standard shape", "roof_shape_standard.pt"))


def roof_models():
    """{training name: loaded model} for the weights shipped in models/ (absent ones left out)."""
    return {name: load_roof_shape_model(str(REPO / "models" / filename))
            for name, filename in ROOF_MODELS if (REPO / "models" / filename).is_file()}


def synthetic_scenes(seeds, sizes):
    for seed, size in zip(seeds, sizes):
        scene = generate_scene(seed=seed, size_m=float(size))
        yield f"synthetic seed {seed}, {size:g} m", scene, float(size)


def error_budget(scores) -> dict:
    """Where the 2D errors are (m2): whole buildings missed or invented vs the edges of matched ones."""
    b = scores.per_building
    matched = [r for r in b if r["matched"]]
    fn_missed = sum(r["fn_area_m2"] for r in b if r["ref_building"] > 0 and not r["matched"])
    fp_invented = sum(r["fp_area_m2"] for r in b if r["ref_building"] < 0)
    ratio = [r["area_test_m2"] / r["area_ref_m2"] for r in matched if r["area_ref_m2"] > 0]
    return dict(fn_m2=scores.counts["fn_2d_m2"], fn_missed_buildings_m2=fn_missed,
                fp_m2=scores.counts["fp_2d_m2"], fp_invented_buildings_m2=fp_invented,
                n_missed=sum(1 for r in b if r["ref_building"] > 0 and not r["matched"]),
                n_invented=sum(1 for r in b if r["ref_building"] < 0),
                matched_area_ratio=float(np.median(ratio)) if ratio else None,
                matched_height_error_68_m=float(np.median([r["height_error_68_m"] for r in matched]))
                if matched else None)


def score_scene(name, result, truth_dsm, truth_dtm, truth_mask, out_dir):
    """Render the models on the reference grid and score them; writes the scene's HTML report."""
    ref_dsm = truth_dsm.array.astype(np.float64)
    ref_dtm = truth_dtm.array.astype(np.float64)
    ref_mask = truth_mask.array > 0
    dsm, mask, ids = rasterize_models(result.triangles, truth_dsm.transform, truth_dsm.shape, fill=ref_dtm)
    scores = evaluate_reconstruction(ref_dsm, ref_dtm, ref_mask, dsm, mask, truth_dsm.cell_size,
                                     test_ids=ids, truth_shapes=result.truth_shape,
                                     predicted_shapes=result.roof_shape)
    safe = "".join(c if c.isalnum() else "_" for c in name).strip("_")
    report = write_evaluation_report(str(out_dir / f"report_{safe}.html"), scores, ref_dsm, dsm, ref_mask,
                                     mask, title=f"RoofRecon benchmark: {name}")
    return scores, report


def run_scene(name, cloud, input_mask, truth, seed, models, out_dir, tile_size=None):
    """Pipeline + evaluation of one scene: a dict for the JSON."""
    print(f"\n=== {name}: {len(cloud)} points", flush=True)
    truth_dsm, truth_dtm, truth_mask = truth
    t0 = time.perf_counter()
    result = run_pipeline(cloud, input_mask, seed, roof_models=models)
    entry = dict(scene=name, points=len(cloud), tile_size_m=tile_size, pipeline_seed=seed,
                 shape_source=result.shape_source, buildings_modelled=result.n_buildings_modelled,
                 stages=[r.__dict__ for r in result.log.records])
    if result.truth_shape is not None:
        from roofrecon.core.evaluation.metrics import building_shape_accuracy, roof_shape_accuracy
        entry["shape_accuracy"], entry["shape_confusion"], entry["building_shape_accuracy"] = {}, {}, {}
        for training, predicted in result.shapes_by_model.items():
            acc, _, confusion = roof_shape_accuracy(result.truth_shape, predicted)
            entry["shape_accuracy"][training] = 100.0 * acc if acc == acc else None
            entry["shape_confusion"][training] = confusion.tolist()
            acc = building_shape_accuracy(result.cluster_id, result.truth_shape, predicted)
            entry["building_shape_accuracy"][training] = 100.0 * acc if acc == acc else None
    log = StageLog()
    scored = None
    if result.triangles:
        with log.stage("Rasterize and evaluate"):
            scored = score_scene(name, result, truth_dsm, truth_dtm, truth_mask, out_dir)
        entry["stages"].append(log.records[0].__dict__)
    if scored is not None:
        scores, report = scored
        entry["scores"] = {k: v for k, v in scores.as_dict().items() if k not in ("per_building",)}
        entry["error_budget"] = error_budget(scores)
        entry["report"] = os.path.relpath(report, REPO)
    entry["seconds_total"] = time.perf_counter() - t0
    for r in entry["stages"]:
        print(f"  {r['name']:<36} {r['status']:<8} {r['seconds']:7.1f} s {r['peak_mb']:7.0f} MB  {r['note']}")
    return entry


def fmt(v, digits=2):
    return "-" if v is None or v != v else f"{v:.{digits}f}"


def markdown(entries, commit, models):
    lines = [f"# RoofRecon benchmark ({commit}, {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC)", ""]
    names = [n for n, _ in ROOF_MODELS]
    lines += ["## Roof-shape segmentation accuracy (%): per point, and per building (majority shape)", "",
              "| scene | " + " | ".join(f"{n}: points | {n}: buildings" for n in names) + " |",
              "|---|" + "---|---|" * len(names)]
    for e in entries:
        acc, bacc = e.get("shape_accuracy", {}), e.get("building_shape_accuracy", {})
        why = "" if "synthetic" in e["scene"] else " (truth: lidar slope)"
        if not acc:
            why += f" ({e.get('shape_source') or 'classifier missing'})"
        lines.append(f"| {e['scene']}{why} | "
                     + " | ".join(f"{fmt(acc.get(n), 1)} | {fmt(bacc.get(n), 1)}" for n in names) + " |")
    for aoi, (standard, ours) in PAPER_SHAPE_ACCURACY.items():
        lines.append(f"| paper {aoi} | " + " | ".join(f"{fmt(ours if n == 'synthesized' else standard, 1)} | -"
                                                    for n in names) + " |")
    missing = [f"models/{f}" for n, f in ROOF_MODELS if n not in models]
    if missing:
        lines += ["", f"Not shipped (column empty): {', '.join(missing)}."]
    lines += ["", "## Reconstruction: completeness, correctness, IoU (Bosch et al. 2017)", "",
              "| scene | comp 2D | corr 2D | IoU 2D | comp 3D | corr 3D | IoU 3D | height err 68% (m) |"
              " ref / modelled / matched |", "|---|---|---|---|---|---|---|---|---|"]
    for e in entries:
        s = e.get("scores")
        if s is None:
            lines.append(f"| {e['scene']} | " + " | ".join("-" * 1 for _ in range(7)) + " | no models |")
            continue
        lines.append(f"| {e['scene']} | " + " | ".join(fmt(s[k]) for k in SCORE_KEYS)
                     + f" | {fmt(s['height_error_68_m'])} | {s['n_ref_buildings']} / {s['n_test_buildings']}"
                     f" / {s['n_matched']} |")
    for aoi, s in PAPER_SCORES.items():
        lines.append(f"| paper {aoi} | " + " | ".join(fmt(s[k]) for k in SCORE_KEYS) + " | - | - |")
    lines += ["", "## Where the 2D error is (from the per-building matching)", "",
              "| scene | FN m2 | of it in unmatched ref buildings | FP m2 | of it in unmatched test buildings |"
              " matched: median area test/ref | matched: median height err 68% (m) |",
              "|---|---|---|---|---|---|---|"]
    for e in entries:
        b = e.get("error_budget")
        if b:
            lines.append(f"| {e['scene']} | {b['fn_m2']:.0f} | {b['fn_missed_buildings_m2']:.0f} "
                         f"({b['n_missed']} bldg) | {b['fp_m2']:.0f} | {b['fp_invented_buildings_m2']:.0f} "
                         f"({b['n_invented']} bldg) | {fmt(b['matched_area_ratio'])} | "
                         f"{fmt(b['matched_height_error_68_m'])} |")
    lines += ["", "Unmatched = no partner at IoU >= 0.5 (missed, invented, or split/merged with a neighbour). "
              "The synthetic scenes' input mask misses one building and adds one false polygon on purpose "
              "(core/synthetic/scene.py); the real scenes get the reference mask itself as input."]
    sized = [e for e in entries if e.get("tile_size_m")]
    if sized:
        stage_names = list(dict.fromkeys(r["name"] for e in sized for r in e["stages"]))
        head = " | ".join(f"{e['tile_size_m']:g} m ({e['points'] / 1000:.0f}k pts)" for e in sized)
        lines += ["", "## Time (s) and peak memory per stage and tile size", "",
                  "Process RSS at the stage's peak, and (+) its rise above the RSS when the stage began.", "",
                  f"| stage | {head} |", "|---|" + "---|" * len(sized)]
        for stage in stage_names:
            cells = []
            for e in sized:
                r = next((r for r in e["stages"] if r["name"] == stage), None)
                if r is None or r["status"] != "ok":
                    cells.append(r["status"] if r else "-")
                else:
                    cells.append(f"{r['seconds']:.1f} s / {r['peak_mb']:.0f} MB (+{r['extra_mb']:.0f})")
            lines.append(f"| {stage} | " + " | ".join(cells) + " |")
        lines.append("| total | " + " | ".join(f"{e['seconds_total']:.0f} s" for e in sized) + " |")
    problems = sorted({f"{r['name']}: {r['status']} ({r['note']})" for e in entries for r in e["stages"]
                       if r["status"] != "ok"})
    if problems:
        lines += ["", "## Stages not run", ""] + [f"- {p}" for p in problems]
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2], help="none: real lidar only")
    parser.add_argument("--sizes", type=float, nargs="*", default=[150.0, 200.0, 300.0])
    parser.add_argument("--quick", action="store_true", help="small tiles (60, 80, 100 m), for a smoke run")
    parser.add_argument("--no-real", action="store_true", help="skip the real lidar of ../shared/data")
    parser.add_argument("--out", default=str(REPO / "bench_output"))
    args = parser.parse_args()
    if args.quick:
        args.sizes = [60.0, 80.0, 100.0][:len(args.seeds)]
    if len(args.sizes) != len(args.seeds):
        parser.error("give as many --sizes as --seeds")
    try:
        import torch
        torch.set_num_threads(1)
    except ImportError:
        pass
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip() or "unknown"
    models = roof_models()
    print(f"roof shape classifiers: {', '.join(models) or 'none shipped in models/'}")
    entries = []
    for name, scene, size in synthetic_scenes(args.seeds, args.sizes):
        entries.append(run_scene(name, scene.cloud, scene.building_mask,
                                 (scene.truth_dsm, scene.truth_dtm, scene.truth_mask), 0, models, out_dir,
                                 tile_size=size))
    if not args.no_real:
        from lidar_reference import lidar_scenes, shared_data_folder
        folder = shared_data_folder(str(REPO))
        if folder is None:
            print("../shared/data is absent: no real lidar scenes")
        else:
            for scene in lidar_scenes(folder, seed=0):
                entry = run_scene(f"{scene.name} (lidar -> {scene.density_per_m2:.1f} pts/m2)", scene.cloud,
                                  scene.input_mask, (scene.truth_dsm, scene.truth_dtm, scene.truth_mask), 0,
                                  models, out_dir)
                entry["original_points"] = scene.original_points
                entries.append(entry)
    text = markdown(entries, commit, models)
    (out_dir / "benchmarks.md").write_text(text)
    (out_dir / "benchmarks.json").write_text(json.dumps(dict(commit=commit, entries=entries), indent=1,
                                                        default=str))
    print("\n" + text)
    print(f"written: {out_dir / 'benchmarks.md'}, {out_dir / 'benchmarks.json'}, report_*.html")


if __name__ == "__main__":
    main()
