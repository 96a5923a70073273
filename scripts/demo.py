"""The main job on the built-in demo scene, run through qgis_process the way a user would script it.

Generates the synthetic satellite scene, reconstructs its buildings and evaluates them against the
scene's ground truth, then prints what was written and a one-screen summary.
Usage: .venv/bin/python scripts/demo.py [--seed N] [--size M] [--out demo_output]
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def qgis_process_command() -> str:
    exe = shutil.which("qgis_process.bin") or "/usr/bin/qgis_process.bin"
    if not os.path.exists(exe):
        exe = shutil.which("qgis_process") or sys.exit("qgis_process not found: run `make setup` first")
    return exe


def environment() -> dict:
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if ".pyenv" not in p)
    env["QGIS_PLUGINPATH"] = os.path.join(REPO, ".build", "plugins")
    env.setdefault("QT_QPA_PLATFORM", "offscreen")
    env.setdefault("PROJ_DATA", "/usr/share/proj")
    # qgis_process embeds the system Python: let it see the venv's pip packages (laspy, lazrs, CSF)
    env["PYTHONPATH"] = sysconfig.get_paths()["purelib"]
    return env


def available_algorithms(exe: str, env: dict) -> set:
    out = subprocess.run([exe, "list", "--json"], env=env, capture_output=True, text=True, check=True).stdout
    listing = json.loads(out[out.index("{"):])
    return set(listing["providers"].get("roofrecon", {}).get("algorithms", {}))


def run(exe: str, env: dict, algorithm: str, **parameters) -> dict:
    """One qgis_process run; returns the algorithm's outputs."""
    args = [exe, "run", algorithm, "--json", "--"] + [f"{k}={v}" for k, v in parameters.items()]
    print(f"\n$ qgis_process run {algorithm} -- " + " ".join(f"{k}={v}" for k, v in parameters.items()))
    t0 = time.time()
    proc = subprocess.run(args, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.stderr.write(proc.stdout[-4000:] + proc.stderr[-4000:])
        sys.exit(f"{algorithm} failed (exit {proc.returncode})")
    result = json.loads(proc.stdout[proc.stdout.index("{"):])
    outputs = result.get("results", {})
    print(f"  done in {time.time() - t0:.1f} s")
    for key, value in sorted(outputs.items()):
        if isinstance(value, str) and os.path.exists(value.split("|")[0]):
            print(f"  {key}: {value}")
    return outputs


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--size", type=float, default=300.0)
    parser.add_argument("--out", default=os.path.join(REPO, "demo_output"))
    args = parser.parse_args()
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    exe, env = qgis_process_command(), environment()
    have = available_algorithms(exe, env)
    t_start = time.time()

    scene = run(exe, env, "roofrecon:generatescene", SEED=args.seed, SIZE=args.size,
                OUTPUT_FOLDER=os.path.join(out, "scene"))
    points, mask = scene["OUTPUT_POINTS"], scene["MASK"]
    summary = {}
    if "roofrecon:reconstruct" in have:
        result = run(exe, env, "roofrecon:reconstruct", POINTS=points, MASK=mask, SEED=args.seed,
                     OUTPUT_DTM=os.path.join(out, "dtm.tif"),
                     OUTPUT_POINTS=os.path.join(out, "labelled_points.laz"),
                     ROOFS=os.path.join(out, "roofs.gpkg"), BUILDINGS=os.path.join(out, "buildings.gpkg"),
                     FOOTPRINTS=os.path.join(out, "footprints.gpkg"),
                     CITYJSON=os.path.join(out, "buildings.city.json"), OBJ=os.path.join(out, "buildings.obj"))
        summary.update({k: v for k, v in result.items() if not isinstance(v, str)})
        buildings = result.get("BUILDINGS")
    else:
        buildings = run_stages(exe, env, have, points, mask, out, args.seed, summary)
    if "roofrecon:evaluate" in have and buildings:
        labelled = os.path.join(out, "labelled_points.laz")
        extra = {"POINTS": labelled} if os.path.exists(labelled) else {}
        result = run(exe, env, "roofrecon:evaluate", BUILDINGS=buildings, **extra,
                     REFERENCE_DSM=scene["TRUTH_DSM"], REFERENCE_DTM=scene["TRUTH_DTM"],
                     REFERENCE_MASK=scene["TRUTH_MASK"], OUTPUT_JSON=os.path.join(out, "evaluation.json"),
                     OUTPUT_TABLE=os.path.join(out, "evaluation.gpkg"),
                     OUTPUT_HTML=os.path.join(out, "evaluation.html"))
        json_path = result.get("OUTPUT_JSON")
        if json_path and os.path.exists(json_path):
            with open(json_path) as f:
                scores = json.load(f)
            summary.update({k: v for k, v in scores.items() if isinstance(v, (int, float))})
    print_summary(summary, out, time.time() - t_start)


def run_stages(exe, env, have, points, mask, out, seed, summary):
    """The stage algorithms one by one, as far as they exist."""
    buildings = None
    if "roofrecon:groundfilter" in have:
        r = run(exe, env, "roofrecon:groundfilter", POINTS=points,
                OUTPUT_POINTS=os.path.join(out, "ground.laz"), OUTPUT_DTM=os.path.join(out, "dtm.tif"))
        dtm, points = r["OUTPUT_DTM"], r["OUTPUT_POINTS"]
    else:
        return None
    if "roofrecon:extractbuildings" in have:
        r = run(exe, env, "roofrecon:extractbuildings", POINTS=points, MASK=mask, DTM=dtm,
                OUTPUT_POINTS=os.path.join(out, "buildings.laz"),
                FOOTPRINTS=os.path.join(out, "clusters.gpkg"))
        points = r["OUTPUT_POINTS"]
    if "roofrecon:smoothroofs" in have:
        r = run(exe, env, "roofrecon:smoothroofs", POINTS=points,
                OUTPUT_POINTS=os.path.join(out, "smoothed.laz"))
        points = r["OUTPUT_POINTS"]
    if "roofrecon:segmentroofshapes" in have:
        r = run(exe, env, "roofrecon:segmentroofshapes", POINTS=points, SEED=seed,
                OUTPUT_POINTS=os.path.join(out, "labelled_points.laz"))
        points = r["OUTPUT_POINTS"]
    if "roofrecon:fitprimitives" in have:
        r = run(exe, env, "roofrecon:fitprimitives", POINTS=points, SEED=seed,
                OUTPUT_POINTS=os.path.join(out, "primitives.laz"),
                PRIMITIVES=os.path.join(out, "primitives.gpkg"))
        points, primitives = r["OUTPUT_POINTS"], r.get("PRIMITIVES")
        if "roofrecon:buildmodels" in have:
            r = run(exe, env, "roofrecon:buildmodels", POINTS=points, PRIMITIVES=primitives, DTM=dtm,
                    ROOFS=os.path.join(out, "roofs.gpkg"), BUILDINGS=os.path.join(out, "buildings.gpkg"),
                    FOOTPRINTS=os.path.join(out, "footprints.gpkg"),
                    CITYJSON=os.path.join(out, "buildings.city.json"), OBJ=os.path.join(out, "buildings.obj"))
            buildings = r.get("BUILDINGS")
    return buildings


def print_summary(summary: dict, out: str, seconds: float):
    print("\n" + "=" * 72)
    print(f"RoofRecon demo: outputs in {out}  ({seconds:.0f} s in all)")
    for name in sorted(os.listdir(out)):
        path = os.path.join(out, name)
        if os.path.isfile(path):
            print(f"  {name:<32} {os.path.getsize(path) / 1e6:8.2f} MB")
    for key, value in summary.items():
        print(f"  {key:<32} {value:.3f}" if isinstance(value, float) else f"  {key:<32} {value}")
    print("=" * 72)


if __name__ == "__main__":
    main()
