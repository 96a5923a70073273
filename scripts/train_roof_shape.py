"""Train the roof shape model on synthesized roofs; makes the shipped models/roof_shape.pt.

    .venv/bin/python scripts/train_roof_shape.py --out models/roof_shape.pt --seed 0 --epochs 20 --threads 1 --average-last 10
    .venv/bin/python scripts/train_roof_shape.py --out models/roof_shape_standard.pt --seed 0 --epochs 20 --source standard --threads 1 --average-last 10

The real lidar in ../shared/data is deliberately not used: it is held out for the benchmark.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
PLUGINS = os.path.join(os.path.dirname(HERE), ".build", "plugins")


def _import_plugin():
    """Import the checkout as the package `roofrecon`, whatever its folder is called."""
    repo = os.path.dirname(HERE)
    link = os.path.join(PLUGINS, "roofrecon")
    if not os.path.exists(link):
        os.makedirs(PLUGINS, exist_ok=True)
        os.symlink(repo, link, target_is_directory=True)
    sys.path.insert(0, PLUGINS)


def scene_flat_patches(n_scenes: int, spec, randomised: bool):
    """Flat buildings of generated scenes with seeds 1000.. (the benchmark holds out seeds 0-99); with
    `randomised`, each scene seen by its own noise model drawn from the spec's domain-randomisation ranges."""
    import numpy as np

    from roofrecon.core.roof_shape.synthesis import flat_roof_patches, randomised_noise_model
    from roofrecon.core.synthetic.scene import TRUTH_BUILDING_ID, TRUTH_ROOF_SHAPE, generate_scene

    patches = []
    for seed in range(1000, 1000 + n_scenes):
        noise = randomised_noise_model(np.random.default_rng(seed), spec) if randomised else None
        c = generate_scene(seed=seed, size_m=200.0, noise_model=noise).cloud
        patches += flat_roof_patches(c.xyz, c.rgb, c.extra[TRUTH_BUILDING_ID], c.extra[TRUTH_ROOF_SHAPE])
    return patches


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="models/roof_shape.pt")
    ap.add_argument("--source", choices=("realistic", "standard"), default="realistic")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--n-train", type=int, default=3000, help="complex training roofs")
    ap.add_argument("--n-val", type=int, default=300, help="validation roofs (another seed)")
    ap.add_argument("--points", type=int, default=512, help="points per sample")
    ap.add_argument("--width", type=int, default=32)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--lr-step", type=int, default=20000, help="the learning rate x0.7 every this many steps")
    ap.add_argument("--average-last", type=int, default=0,
                    help="ship the average of the weights of the last N epochs (0: the best epoch)")
    ap.add_argument("--scene-patches", type=int, default=6,
                    help="generated scenes (seeds 1000..) whose flat buildings are bent too; 0: none")
    ap.add_argument("--domain-randomisation", action="store_true",
                    help="most roofs (and each scene) seen by a noise model drawn between the training presets "
                         "(issue 20); off: the data the shipped weights were trained on")
    args = ap.parse_args(argv)
    _import_plugin()
    import torch

    from roofrecon.core.progress import Progress
    from roofrecon.core.roof_shape import (save_roof_shape_model, synthesize_training_roofs,
                                           train_roof_shape_model)
    from roofrecon.core.roof_shape.synthesis import DOMAIN_RANDOMISATION, RoofSynthesisSpec

    torch.set_num_threads(args.threads)
    t0 = time.time()
    spec = RoofSynthesisSpec(**(DOMAIN_RANDOMISATION if args.domain_randomisation else {}))
    patches = (scene_flat_patches(args.scene_patches, spec, args.domain_randomisation)
               if args.source == "realistic" else None)
    # Seeds: training roofs from seed*1000+1000.., validation from a disjoint range.
    train = synthesize_training_roofs(args.n_train, 1000 + args.seed * 1000, args.source,
                                      flat_patches=patches, points_per_roof=args.points, spec=spec)
    val = synthesize_training_roofs(args.n_val, 500 + args.seed, args.source, points_per_roof=args.points, spec=spec)
    print(f"{len(patches or [])} flat patches from generated scenes", flush=True)
    print(f"synthesized {len(train)} + {len(val)} roofs in {time.time() - t0:.0f} s", flush=True)
    def describe(history):
        return {"training_data": {
            "source": args.source, "n_train_roofs": args.n_train, "n_val_roofs": args.n_val,
            "train_seed": 1000 + args.seed * 1000, "val_seed": 500 + args.seed,
            "scene_patch_seeds": [1000, 1000 + args.scene_patches - 1] if patches else [],
            "scene_patch_noise_models": ("one per scene, synthesis.randomised_noise_model(default_rng(seed), spec)"
                                         if patches and args.domain_randomisation else None),
            "description": ("complex roofs of 1-3 simple roofs synthesized by core.roof_shape.synthesis: "
                            + ("flat patches (satellite-stereo model, generated scenes) bent into cylinders/"
                               "spheres, tilted into sloped planes, with HVAC/parapet clutter, trees, smeared edges"
                               + ("; domain randomisation: most roofs seen by a noise model drawn between the "
                                  "training presets, its matching window and correlated noise applied to the "
                                  "composed roof" if args.domain_randomisation else "")
                               if args.source == "realistic" else "ideal shapes plus Gaussian noise"))},
            "command": "scripts/train_roof_shape.py " + " ".join(argv if argv is not None else sys.argv[1:]),
            "history": history, "train_seconds": round(time.time() - t0, 1)}

    def checkpoint(best, history):  # the best model so far is on disk after every epoch
        save_roof_shape_model(best, args.out, describe(history))

    model, history = train_roof_shape_model(
        train, val, epochs=args.epochs, batch_size=args.batch_size, seed=args.seed, width=args.width,
        lr_step=args.lr_step, points_per_sample=args.points, progress=Progress(log=lambda m: print(m, flush=True)),
        checkpoint=checkpoint, average_last=args.average_last, synthesis_spec=spec)
    save_roof_shape_model(model, args.out, describe(history))
    print(f"wrote {args.out} in {time.time() - t0:.0f} s; best validation accuracy "
          f"{model.metadata['training']['best_val_accuracy']:.4f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
