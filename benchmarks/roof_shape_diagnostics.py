"""Which curved roofs does the roof shape network miss, and does their geometry set them apart?

    PROJ_DATA=/usr/share/proj .venv/bin/python benchmarks/roof_shape_diagnostics.py [--seeds 0-5]
        [--size 200] [--model models/roof_shape.pt]

Per curved building of the generated scenes (the network sees their raw satellite-like points, as in
bench_roof_shape.py): its size (plan_extent), relief, the share of its points the network calls curved, and how
well a cylinder, a sphere and planes fit those points (RMSE in m / share of points fitted, with the
raw-cloud thresholds). The same figures over the true sloped roofs (5th-95th percentile) follow: where
a missed vault fits no better than the sloped roofs do, its geometry under this noise does not tell
it from a gable. Use tuning seeds (100 and up) to try changes; seeds 0-5 are for reporting.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_ransac import RAW_PARAMS, parse_seeds  # noqa: E402  (also puts roofrecon on the path)
from roofrecon.core.primitives.curved_ransac import curved_ransac  # noqa: E402
from roofrecon.core.primitives.multicue_ransac import plan_extent  # noqa: E402
from roofrecon.core.neighbourhood import estimate_normals  # noqa: E402
from roofrecon.core.primitives.parameters import RansacParameters  # noqa: E402
from roofrecon.core.primitives.fitting import segment_planes, segmentation_rmse  # noqa: E402

CURVED = (2, 3)


def curved_fit(xyz, normals, kind, params):
    """(RMSE, share of points fitted) of the curved primitives RANSAC finds, NaN RMSE if none."""
    labels, found = curved_ransac(xyz, normals, kind, params, seed=0)
    rmse = float(np.sqrt(np.mean([f["rmse_m"] ** 2 for f in found]))) if found else float("nan")
    return rmse, float(np.mean(labels >= 0))


def planes_fit(xyz, params):
    """(RMSE, share of points fitted, planes) of the hierarchical plane segmentation."""
    seg = segment_planes(xyz, None, None, params, 0, "hierarchical", (0.0, params.max_slope_deg))
    return segmentation_rmse(xyz, seg), float(np.mean(seg.labels >= 0)), len(seg.normals)


def roof_row(xyz, predicted, params):
    """Size, relief, network verdict and geometric fits of one roof's points."""
    local = xyz - xyz.mean(axis=0)
    width, length = plan_extent(local[:, :2])
    normals = estimate_normals(local, k=12)
    return dict(points=len(xyz), width_m=width, length_m=length,
                relief_m=float(np.subtract(*np.percentile(local[:, 2], [95, 5]))),
                called_curved=float(np.isin(predicted, CURVED).mean()),
                cylinder=curved_fit(local, normals, "cylinder", params),
                sphere=curved_fit(local, normals, "sphere", params), planes=planes_fit(local, params))


def scene_rows(seed, size_m, model, params):
    from roofrecon.core.roof_shape import segment_roof_shapes
    from roofrecon.core.synthetic.scene import generate_scene

    c = generate_scene(seed=seed, size_m=size_m).cloud
    cid, truth = c.extra["truth_building_id"], c.extra["truth_roof_shape"]
    predicted, _ = segment_roof_shapes(c.xyz, cid, c.rgb, model=model, seed=0)
    rows = []
    for b in np.unique(cid[cid >= 0]):  # loop over buildings
        own = cid == b
        for shape, points in (("curved", own & np.isin(truth, CURVED)), ("sloped", own & (truth == 1))):
            if points.sum() >= 20 and (shape == "curved" or not (own & np.isin(truth, CURVED)).any()):
                rows.append(dict(seed=seed, building=int(b), truth=shape,
                                 **roof_row(c.xyz[points], predicted[points], params)))
    return rows


def fits(r):
    return " | ".join(f"{r[k][0]:.2f} / {r[k][1]:.2f}" for k in ("cylinder", "sphere", "planes"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0-5")
    ap.add_argument("--size", type=float, default=200.0)
    ap.add_argument("--model", default=os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                                    "models", "roof_shape.pt"))
    args = ap.parse_args(argv)
    import torch

    from roofrecon.core.roof_shape import load_roof_shape_model

    torch.set_num_threads(1)
    model = load_roof_shape_model(args.model)
    params = RansacParameters(**RAW_PARAMS)
    rows = [r for s in parse_seeds(args.seeds) for r in scene_rows(s, args.size, model, params)]
    print("| seed | building | points | width x length (m) | relief (m) | called curved | cylinder RMSE / share "
          "| sphere | planes |\n|---|---|---|---|---|---|---|---|---|")
    for r in (r for r in rows if r["truth"] == "curved"):
        mark = "" if r["called_curved"] > 0.5 else " **missed**"
        print(f"| {r['seed']} | {r['building']}{mark} | {r['points']} | {r['width_m']:.1f} x {r['length_m']:.1f} "
              f"| {r['relief_m']:.1f} | {r['called_curved']:.2f} | {fits(r)} |")
    sloped = [r for r in rows if r["truth"] == "sloped"]
    if sloped:
        def span(key, i):
            v = np.array([r[key][i] for r in sloped], float)
            v = v[np.isfinite(v)]
            return f"{np.percentile(v, 5):.2f}-{np.percentile(v, 95):.2f}" if len(v) else "-"
        called = sum(r["called_curved"] > 0.5 for r in sloped)
        print(f"\n{len(sloped)} sloped roofs, {called} of them called curved; 5th-95th percentiles, RMSE / share: "
              + ", ".join(f"{k} {span(k, 0)} / {span(k, 1)}" for k in ("cylinder", "sphere", "planes")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
