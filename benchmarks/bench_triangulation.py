"""Benchmark of the polygon triangulation (core/models/triangulation.py) inside model building.

    PROJ_DATA=/usr/share/proj .venv/bin/python benchmarks/bench_triangulation.py [--size 300] [--seed 101]
        [--repo DIR] [--cache DIR]

On a synthetic scene with its truth primitives (stages 7-8 alone, as bench_models' first row):
the whole build_building_models time and the triangulation's share of it (triangulate_polygon and
triangulate_polygons as building_solid calls them), the time of model_triangles over every model
(what export and rasterizing pay) and of rasterize's triangulate_faces over their surfaces (what
'Rasterize building models' pays), with the number of triangles and of slivers (area at most
SLIVER_AREA_RATIO times the longest edge squared) the triangulation made. Times are CPU seconds of
this process: the machine may be shared. --repo runs another checkout's core (e.g. an older commit
unpacked with git archive) on the same scene; --cache keeps the scene between runs (a 1 km tile
takes about a minute to generate).
"""
from __future__ import annotations

import argparse
import os
import pickle
import sys
import tempfile
import time

import numpy as np

SLIVER_AREA_RATIO = 1e-3  # the triangulation's own sliver test: area <= ratio * longest edge ** 2


def _import_roofrecon(repo: str):
    plugins = tempfile.mkdtemp(prefix="roofrecon-bench-")
    os.symlink(os.path.abspath(repo), os.path.join(plugins, "roofrecon"))
    sys.path.insert(0, plugins)
    sys.path.insert(0, os.path.join(os.path.abspath(repo), "benchmarks"))


def _scene_inputs(size_m: float, seed: int, cache: str):
    path = os.path.join(cache, f"scene_{size_m:g}m_seed{seed}.pkl") if cache else ""
    if path and os.path.isfile(path):
        with open(path, "rb") as f:
            return pickle.load(f)
    from bench_models import truth_primitives
    from roofrecon.core.synthetic.scene import TRUTH_BUILDING_ID, TRUTH_PLANE_ID, generate_scene

    t = time.perf_counter()
    scene = generate_scene(seed=seed, size_m=size_m, density_per_m2=6.0, noise_rms_m=0.4)
    print(f"scene generated in {time.perf_counter() - t:.1f} s")
    cloud = scene.cloud
    cid = cloud.extra[TRUTH_BUILDING_ID].astype(np.int32)
    pid = np.where(cid >= 0, cloud.extra[TRUTH_PLANE_ID], -1).astype(np.int32)
    prims = truth_primitives(scene)
    for p in prims:
        sel = pid == p.primitive_id
        p.n_inliers = int(sel.sum())
        p.rmse_m = float(np.sqrt(np.mean(p.distance(cloud.xyz[sel]) ** 2))) if sel.any() else 0.0
    inputs = (cloud.xyz, cid, pid, prims, scene.truth_dtm)
    if path:
        os.makedirs(cache, exist_ok=True)
        with open(path, "wb") as f:
            pickle.dump(inputs, f)
    return inputs


class _Tally:
    seconds, polygons, triangles, slivers = 0.0, 0, 0, 0


def _counted(function, tally: _Tally):
    """triangulate_polygon or triangulate_polygons timed into `tally`, with the polygons, triangles
    and slivers it made."""
    def counted(*args, **kwargs):
        t = time.process_time()
        out = function(*args, **kwargs)
        tally.seconds += time.process_time() - t
        pts, tris = out[0], out[1]
        tally.polygons += len(out[2]) if len(out) == 3 else 1
        a, b, c = (pts[tris[:, k], :2] for k in range(3))
        area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
        longest = np.max([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                          np.linalg.norm(a - c, axis=1)], axis=0) if len(tris) else np.zeros(0)
        tally.triangles += len(tris)
        tally.slivers += int(np.sum(area <= SLIVER_AREA_RATIO * longest ** 2))
        return out
    return counted


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--repo", default=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    ap.add_argument("--cache", default="")
    args = ap.parse_args()
    _import_roofrecon(args.repo)
    from roofrecon.core.models import building_model, building_solid

    xyz, cid, pid, prims, dtm = _scene_inputs(args.size, args.seed, args.cache)
    counted = _Tally()
    # by the names building_solid calls them: partition_solid and (before) surface_triangles one polygon
    # at a time, surfaces_triangles all of a solid's surfaces at once
    building_solid.triangulate_polygon = _counted(building_solid.triangulate_polygon, counted)
    if hasattr(building_solid, "triangulate_polygons"):
        building_solid.triangulate_polygons = _counted(building_solid.triangulate_polygons, counted)
    t = time.process_time()
    faces, models = building_model.build_building_models(xyz, cid, pid, prims, dtm)
    build_s = time.process_time() - t
    build_tri_s, build_calls = counted.seconds, counted.polygons
    t = time.process_time()
    n_tri = sum(len(building_model.model_triangles(m)) for m in models if m.lod)
    export_s = time.process_time() - t
    print(f"repo {args.repo}: {len(xyz):,} points, {len(models)} models "
          f"({sum(m.status == 'ok' for m in models)} ok), {len(faces)} roof faces")
    print(f"build_building_models: {build_s:.2f} CPU s, of which triangulation {build_tri_s:.2f} s "
          f"({build_calls} polygons)")
    print(f"model_triangles of every model: {export_s:.2f} CPU s ({n_tri:,} triangles), of which "
          f"triangulation {counted.seconds - build_tri_s:.2f} s ({counted.polygons - build_calls} polygons)")
    from roofrecon.core.evaluation.rasterize import triangulate_faces
    faces = [[np.vstack([r, r[:1]]) for r in [s.ring] + list(s.holes)]      # closed, as a layer gives them
             for m in models if m.lod for s in m.surfaces[m.lod]]
    t = time.process_time()
    n_plan = len(triangulate_faces(faces))
    print(f"rasterize's triangulate_faces of every model's surfaces (as 'Rasterize building models' reads "
          f"them back): {time.process_time() - t:.2f} CPU s ({len(faces):,} faces, {n_plan:,} triangles)")
    print(f"triangulation overall: {counted.polygons} polygons, {counted.seconds:.2f} s, "
          f"{counted.triangles:,} triangles, {counted.slivers} slivers")


if __name__ == "__main__":
    main()
