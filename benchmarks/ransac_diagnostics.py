"""Why are roof planes missed or wrong? Per-building diagnostics of stage 6 on synthetic scenes.

    PROJ_DATA=/usr/share/proj .venv/bin/python benchmarks/ransac_diagnostics.py [--seeds 100-103]
        [--method hierarchical] [--all]

Use tuning seeds (100 and up), never the benchmark's held-out seeds 0-9. Per building with a miss
(or every building with --all), per true plane: its points, slope, the fitted primitive holding
most of it, the shares each way (cov_t of the true plane in it, cov_f of it from the true plane),
the unfitted share and the verdict: ok, unfitted (mostly left out), merged (its primitive is mostly
another plane: absorbed by a neighbour or a plane across faces) or split (no primitive holds half
of it); then the primitives that match no true plane, with their main truth and pyramid level.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_ransac import parse_seeds, scene_input  # noqa: E402  (also puts roofrecon on the path)
from roofrecon.core.primitives.fitting import fit_roof_primitives  # noqa: E402


def true_plane_verdict(t_mask, fitted):
    """(primitive, cov_t, cov_f, unfitted share, verdict) of one true plane's points."""
    own = fitted[t_mask]
    unfitted = float(np.mean(own < 0))
    if not (own >= 0).any():
        return -1, 0.0, 0.0, unfitted, "unfitted"
    ids, counts = np.unique(own[own >= 0], return_counts=True)
    best = int(ids[np.argmax(counts)])
    cov_t, cov_f = counts.max() / t_mask.sum(), counts.max() / np.sum(fitted == best)
    if cov_t >= 0.5 and cov_f >= 0.5:
        return best, cov_t, cov_f, unfitted, "ok"
    verdict = "unfitted" if unfitted >= 0.5 else "merged" if cov_t >= 0.5 else "split"
    return best, cov_t, cov_f, unfitted, verdict


def building_report(truth, fitted, prims, faces):
    """Lines for one building and its verdict counts."""
    lines, verdicts = [], {}
    for t in [t for t in np.unique(truth) if t >= 0 and np.sum(truth == t) >= 30]:
        face = faces.get(int(t), {})
        slope = np.degrees(np.arccos(abs(face["params"]["normal"][2]))) if face.get("kind") == "plane" else 0.0
        best, cov_t, cov_f, unfitted, verdict = true_plane_verdict(truth == t, fitted)
        verdicts[verdict] = verdicts.get(verdict, 0) + 1
        level = "" if best < 0 else f" level {prims[best].level} {prims[best].kind}"
        lines.append(f"  true {t % 1000:3d} {face.get('kind', '?'):8s} {np.sum(truth == t):5d} pts"
                     f" slope {slope:4.0f} -> primitive {best:4d} cov_t {cov_t:.2f} cov_f {cov_f:.2f}"
                     f" unfitted {unfitted:.2f} {verdict}{level}")
    for f in np.unique(fitted[fitted >= 0]):
        ids, counts = np.unique(truth[fitted == f], return_counts=True)
        main = ids[np.argmax(counts)]
        if main < 0:
            continue  # roof clutter the truth does not model
        share = counts.max() / np.sum(fitted == f)
        if not (share >= 0.5 and counts.max() / np.sum(truth == main) >= 0.5):
            p = prims[int(f)]
            lines.append(f"  WRONG primitive {f} {np.sum(fitted == f)} pts, main truth {main % 1000}"
                         f" ({share:.2f}), slope {p.slope_deg:.0f}, level {p.level} {p.kind}")
    return lines, verdicts


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="100-103")
    ap.add_argument("--method", default="hierarchical")
    ap.add_argument("--all", action="store_true", help="also buildings without a miss")
    args = ap.parse_args()
    total = {}
    for seed in parse_seeds(args.seeds):
        xyz, rgb, bid, shape, truth, faces = scene_input(seed, 150.0, False)
        pid, prims = fit_roof_primitives(xyz, bid, shape, rgb, seed=seed, method=args.method)
        roof = (bid >= 0) & (shape <= 3)
        for b in np.unique(bid[roof]):
            m = roof & (bid == b)
            lines, verdicts = building_report(truth[m], pid[m], prims, faces)
            for k, v in verdicts.items():
                total[k] = total.get(k, 0) + v
            wrong = any(line.startswith("  WRONG") for line in lines)
            if args.all or wrong or set(verdicts) - {"ok"}:
                shapes = np.bincount(shape[m], minlength=4)[:4]
                print(f"seed {seed} building {b}: {m.sum()} points, roof shapes {shapes}")
                print("\n".join(lines))
    print("true planes by verdict:", total)


if __name__ == "__main__":
    main()
