"""The whole pipeline (core/pipeline.py `reconstruct_buildings`, serial, in memory) on a synthetic tile:
per-stage wall and CPU seconds and a fingerprint of every stage's output, to show that a speed-up
changes no result (issue 24).

    .venv/bin/python benchmarks/pipeline_fingerprint.py [--size 500] [--seed 0] [--profile OUT.prof]
        [--workers 1] [--out bench_output/fingerprint.json] [--compare OTHER.json] [--snapshots DIR]
    .venv/bin/python benchmarks/pipeline_fingerprint.py --from-snapshot DIR --stage models [--profile ...]

The tile is bench_pipeline.py's (generate_scene's defaults: 6 points per m2), made once and cached as a
pickle under .cache/. The fingerprint holds, after each stage, the SHA-1 of the cloud's arrays (xyz,
classes, stage dimensions), of the DTM, of the primitives (kind, ids, parameters, counts) and of the
faces' and models' coordinates and attributes, each as exact bytes: equal hashes mean results equal
to the last bit. --compare prints which differ (exit code 1 if any). --snapshots keeps the state
before each stage, so that --from-snapshot can run one stage alone on the same input. With --workers,
the seconds at which each run of buildings came back from the workers (load balance).
"""
from __future__ import annotations

import argparse
import cProfile
import hashlib
import json
import os
import pickle
import pstats
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / ".build" / "plugins"))
if not (REPO / ".build" / "plugins" / "roofrecon").exists():
    (REPO / ".build" / "plugins").mkdir(parents=True, exist_ok=True)
    (REPO / ".build" / "plugins" / "roofrecon").symlink_to(REPO, target_is_directory=True)
os.environ.setdefault("PROJ_DATA", "/usr/share/proj")


def _sha(*parts) -> str:
    h = hashlib.sha1()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(str((p.dtype, p.shape)).encode())
            h.update(np.ascontiguousarray(p).tobytes())
        else:
            h.update(repr(p).encode())
    return h.hexdigest()


def _value(v):
    """A parameter as exact bytes (arrays) or its repr (floats print all their digits)."""
    return np.asarray(v) if isinstance(v, (np.ndarray, list, tuple)) else v


def _rings(polygon):
    if polygon is None or polygon.is_empty:
        return [np.zeros((0, 3))]
    polys = getattr(polygon, "geoms", [polygon])
    return [np.asarray(r.coords) for p in polys for r in [p.exterior, *p.interiors]]


def fingerprint(state) -> dict:
    from roofrecon.core.pipeline import PipelineState  # noqa: F401

    cloud = state.cloud
    out = {"n_points": len(cloud),
           "cloud": _sha(cloud.xyz, cloud.classification, cloud.synthetic,
                         *(x for k in sorted(cloud.extra) for x in (k, cloud.extra[k])),
                         *(() if cloud.rgb is None else (cloud.rgb,)))}
    for k in sorted(cloud.extra):
        out[f"dim {k}"] = _sha(cloud.extra[k])
    if state.dtm is not None:
        out["dtm"] = _sha(state.dtm.array, tuple(state.dtm.transform))
    out["n_primitives"] = len(state.primitives)
    out["primitives"] = _sha(*(x for p in state.primitives for x in (
        p.primitive_id, p.building_id, p.kind, p.roof_shape, p.n_inliers, p.rmse_m, p.level, p.slope_deg,
        p.azimuth_deg, *(y for k in sorted(p.params) for y in (k, _value(p.params[k]))),
        *(y for k in sorted(p.extra) for y in (k, _value(p.extra[k]))))))
    out["n_faces"] = len(state.faces)
    out["faces"] = _sha(*(x for f in state.faces for x in (
        f.building_id, f.primitive_id, f.roof_shape, f.kind, f.slope_deg, f.azimuth_deg, f.rmse_m, f.n_points,
        *_rings(f.polygon))))
    out["n_models"] = len(state.models)
    out["models_status"] = {s: sum(m.status == s for m in state.models) for s in ("ok", "fallback", "failed")}
    out["models"] = _sha(*(x for m in state.models for x in (
        m.building_id, m.status, m.reason, m.lod, m.ground_z_m, m.roof_z_min, m.roof_z_median, m.roof_z_max,
        m.roof_shapes, m.rmse_m, m.n_points, *_rings(m.footprint),
        *(y for lod in sorted(m.surfaces) for s in m.surfaces[lod] for y in (lod, s.semantic, s.ring, *s.holes)))))
    return out


def scene(size_m: float, seed: int):
    from roofrecon.core.synthetic.scene import generate_scene

    src = b"".join(p.read_bytes() for p in sorted((REPO / "core" / "synthetic").glob("*.py")))
    path = REPO / ".cache" / f"fingerprint_scene_{size_m:g}m_seed{seed}_{hashlib.sha1(src).hexdigest()[:10]}.pkl"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        s = generate_scene(seed=seed, size_m=size_m)
        with open(path, "wb") as f:
            pickle.dump((s.cloud, s.building_mask, len(s.buildings)), f, protocol=pickle.HIGHEST_PROTOCOL)
    with open(path, "rb") as f:
        return pickle.load(f)


def main():
    from roofrecon.core.pipeline import PipelineConfig, PipelineState, STAGES, run_stages

    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=float, default=500.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1, help="Dask worker processes of the per-building stages")
    ap.add_argument("--profile", default=None, help="write cProfile stats here (and print the top functions)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--compare", default=None)
    ap.add_argument("--snapshots", default=None)
    ap.add_argument("--from-snapshot", default=None)
    ap.add_argument("--stage", default=None, help="with --from-snapshot: run this stage only")
    args = ap.parse_args()

    config = PipelineConfig(seed=args.seed, workers=args.workers)
    if args.from_snapshot:
        keys = [s.key for s in STAGES]
        with open(Path(args.from_snapshot) / f"before_{args.stage}.pkl", "rb") as f:
            state = pickle.load(f)
        stages = (STAGES[keys.index(args.stage)],)
        info = {"size_m": args.size, "seed": args.seed, "stage": args.stage}
    else:
        cloud, mask, n_buildings = scene(args.size, args.seed)
        state = PipelineState(cloud.subset(slice(None)), mask, n_input=len(cloud))
        stages = STAGES
        info = {"size_m": args.size, "seed": args.seed, "workers": args.workers, "n_points": len(cloud),
                "n_buildings": n_buildings}
    times, prints = {}, {}

    @contextmanager
    def timed(stage):
        if args.snapshots:
            Path(args.snapshots).mkdir(parents=True, exist_ok=True)
            with open(Path(args.snapshots) / f"before_{stage.key}.pkl", "wb") as f:
                pickle.dump(state, f, protocol=pickle.HIGHEST_PROTOCOL)
        t, cpu = time.perf_counter(), time.process_time()
        yield
        times[stage.key] = (round(time.perf_counter() - t, 2), round(time.process_time() - cpu, 2))
        prints[stage.key] = fingerprint(state)

    finished = {}   # per-building stage: seconds from submission to each run's result (--workers > 1)
    if args.workers > 1:
        import roofrecon.core.pipeline as pipeline

        def timed_map(client, function, jobs, progress=None, on_result=None, _map=pipeline.map_in_order):
            start, times = time.perf_counter(), []
            finished.setdefault(function.__name__, []).append(times)

            def record(k, result):
                times.append(round(time.perf_counter() - start, 2))
                if on_result is not None:
                    on_result(k, result)
            return _map(client, function, jobs, progress, record) if progress is not None else \
                _map(client, function, jobs, on_result=record)
        pipeline.map_in_order = timed_map

    profiler = cProfile.Profile() if args.profile else None
    load = os.getloadavg()
    t, cpu = time.perf_counter(), time.process_time()
    if profiler:
        profiler.enable()
    run_stages(state, config, stages, stage_context=timed)
    if profiler:
        profiler.disable()
    times["total"] = (round(time.perf_counter() - t, 2), round(time.process_time() - cpu, 2))
    result = dict(info, load_before=[round(x, 2) for x in load], load_after=[round(x, 2) for x in os.getloadavg()],
                  seconds_wall_cpu=times, run_finish_s=finished, fingerprint=prints)
    for k, (w, c) in times.items():
        print(f"{k:16s} wall {w:7.2f} s  cpu {c:7.2f} s")
    print(f"load before {result['load_before']}, after {result['load_after']}")
    for name, rounds in finished.items():
        print(f"{name}: runs of buildings finished at {rounds} s")
    if profiler:
        profiler.dump_stats(args.profile)
        pstats.Stats(args.profile).sort_stats("tottime").print_stats(25)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=1))
    if args.compare:
        other = json.loads(Path(args.compare).read_text())["fingerprint"]
        differ = [(s, k) for s in prints for k in prints[s] if s in other and other[s].get(k) != prints[s][k]]
        for s, k in differ:
            print(f"DIFFERS after {s}: {k}")
        print("identical" if not differ else f"{len(differ)} differences")
        sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
