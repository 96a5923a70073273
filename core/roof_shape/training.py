"""Training the roof shape network as the paper did: Adam, lr 0.001 x0.7 every 20,000 steps, batch 32,
cross-entropy, rotation / scaling / translation augmentation (section 5.3)."""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import RoofReconError
from ..progress import NO_PROGRESS, Progress
from . import features as F
from .model_file import RoofShapeModel, model_metadata
from .synthesis import RoofSynthesisSpec

RGB_DROP_PROBABILITY = 0.5   # train with and without colour: real clouds come both ways
SCALE_RANGE = (0.8, 1.25)    # uniform in x, y and z, so slopes (the labels) are unchanged
SHIFT_SIGMA = 0.05           # in units of XYZ_SCALE_M (0.75 m)
GRAD_CLIP_NORM = 5.0
POINTS_PER_SAMPLE = 512     # points the network sees at once, in training and in each inference tile


@dataclass
class PreparedRoofs:
    """Roofs padded to one size with their features, ready for batching."""
    features: np.ndarray     # (R, P, C) float32
    knn: np.ndarray          # (R, P, K) int64
    knn_dilated: np.ndarray  # (R, P, Kd) int64
    labels: np.ndarray       # (R, P) int64
    weight: np.ndarray       # (R, P) float32: 0 on padding duplicates


def prepare_roofs(roofs: Sequence, points: int, seed: int = 0) -> PreparedRoofs:
    """Features of each roof computed once (neighbours and normals survive rotation about z and
    uniform scaling, so augmentation can act on the finished features)."""
    rng = np.random.default_rng(seed)
    r = len(roofs)
    out = PreparedRoofs(np.zeros((r, points, F.N_FEATURES), np.float32),
                        np.zeros((r, points, F.K_SMALL), np.int64),
                        np.zeros((r, points, F.K_LARGE // F.DILATION), np.int64),
                        np.zeros((r, points), np.int64), np.zeros((r, points), np.float32))
    for i, (xyz, rgb, labels) in enumerate(roofs):  # loop over roofs, vectorised inside
        n = len(xyz)
        if n > points:
            keep = np.sort(rng.choice(n, points, replace=False))
            xyz, rgb, labels = xyz[keep], None if rgb is None else rgb[keep], labels[keep]
            n = points
        sf = F.sample_features(xyz, rgb, F.cluster_neighbourhoods(xyz))
        # Padding repeats real points: max pools ignore duplicates, the loss weight drops them.
        pad = np.concatenate([np.arange(n), rng.integers(0, n, points - n)])
        out.features[i] = sf.features[pad]
        out.knn[i] = sf.knn[pad]
        out.knn_dilated[i] = sf.knn_dilated[pad]
        out.labels[i] = np.asarray(labels, np.int64)[pad]
        out.weight[i, :n] = 1.0
    return out


def _augment(feats: np.ndarray, rng) -> np.ndarray:
    b = len(feats)
    out = F.rotate_features_z(feats, rng.uniform(0, 2 * np.pi, b), rng.uniform(*SCALE_RANGE, b),
                              rng.normal(0, SHIFT_SIGMA, (b, 2)).astype(np.float32))
    drop = rng.random(b) < RGB_DROP_PROBABILITY
    out[drop, :, 9:13] = 0.0
    return out


def _batch_logits(net, data: PreparedRoofs, idx, rng=None):
    """The network's logits for the roofs idx of data; with rng, of their augmented features."""
    import torch

    feats = data.features[idx] if rng is None else _augment(data.features[idx], rng)
    return net(torch.from_numpy(feats), torch.from_numpy(data.knn[idx]), torch.from_numpy(data.knn_dilated[idx]))


def evaluate_prepared(net, data: PreparedRoofs, batch_size: int = 32) -> Tuple[float, np.ndarray]:
    """Per-point accuracy and confusion matrix (rows truth, columns prediction) without augmentation."""
    import torch

    net.eval()
    confusion = np.zeros((4, 4), np.int64)
    with torch.no_grad():
        for s in range(0, len(data.labels), batch_size):
            sl = slice(s, s + batch_size)
            logits = _batch_logits(net, data, sl)
            pred = logits.argmax(-1).numpy()
            w = data.weight[sl] > 0
            np.add.at(confusion, (data.labels[sl][w], pred[w]), 1)
    return float(np.trace(confusion) / max(confusion.sum(), 1)), confusion


def train_roof_shape_model(train_set: Sequence, val_set: Sequence, epochs: int, batch_size: int = 32,
                           lr: float = 0.001, lr_decay: float = 0.7, lr_step: int = 20000, seed: int = 0,
                           progress: Progress = NO_PROGRESS, width: int = 32, points_per_sample: int = POINTS_PER_SAMPLE,
                           initial: Optional[RoofShapeModel] = None,
                           checkpoint: Optional[Callable[[RoofShapeModel, List[Dict]], None]] = None,
                           average_last: int = 0,
                           synthesis_spec: Optional[RoofSynthesisSpec] = None) -> Tuple[RoofShapeModel, List[Dict]]:
    """Train on labelled roofs [(xyz, rgb|None, labels)]; returns the model with the best validation
    accuracy and the per-epoch history. `initial` fine-tunes an existing model (e.g. on own roofs);
    `checkpoint(best model so far, history)` is called after every epoch (a long run can be stopped).
    average_last > 0: the model returned is instead the average of the weights at the end of the last
    `average_last` epochs (stochastic weight averaging), its BatchNorm statistics recomputed.
    synthesis_spec: the spec the roofs were synthesized from (None: not synthesized), kept in the
    model's metadata so its JSON says what it was trained on."""
    import torch

    from .network import RoofShapeNet

    if not train_set:
        raise RoofReconError("No training roofs")
    if epochs < 1 or batch_size < 1:
        raise RoofReconError("Need at least one epoch and a batch size of at least 1")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    if initial is not None:
        net = copy.deepcopy(initial.net)
        width = int(initial.metadata.get("network", {}).get("width", width))
        points_per_sample = initial.points_per_sample
    else:
        net = RoofShapeNet(width=width)
    prep = progress.part(0.0, 0.1)
    train = prepare_roofs(train_set, points_per_sample, seed)
    prep.update(0.8)
    val = prepare_roofs(val_set, points_per_sample, seed + 1) if val_set else None
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    schedule = torch.optim.lr_scheduler.StepLR(optimiser, step_size=max(int(lr_step), 1), gamma=lr_decay)
    loss_fn = torch.nn.CrossEntropyLoss(reduction="none")
    steps_per_epoch = int(np.ceil(len(train.labels) / batch_size))
    work = progress.part(0.1, 1.0)
    history: List[Dict] = []
    best_state, best_acc = copy.deepcopy(net.state_dict()), -1.0
    averaged, n_averaged = None, 0
    for epoch in range(epochs):
        net.train()
        order = rng.permutation(len(train.labels))
        total, correct, loss_sum, skipped = 0.0, 0.0, 0.0, 0
        for step in range(steps_per_epoch):
            idx = order[step * batch_size:(step + 1) * batch_size]
            if len(idx) < 2:  # BatchNorm needs more than one sample
                continue
            logits = _batch_logits(net, train, idx, rng)
            labels = torch.from_numpy(train.labels[idx])
            weight = torch.from_numpy(train.weight[idx])
            loss = (loss_fn(logits.reshape(-1, 4), labels.reshape(-1)) * weight.reshape(-1)).sum() / weight.sum()
            if not torch.isfinite(loss):  # never let one bad batch poison the weights
                skipped += 1
                continue
            optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), GRAD_CLIP_NORM)
            optimiser.step()
            schedule.step()
            with torch.no_grad():
                hit = (logits.argmax(-1) == labels).float() * weight
            correct += float(hit.sum())
            total += float(weight.sum())
            loss_sum += float(loss) * len(idx)
            work.update((epoch + (step + 1) / steps_per_epoch) / epochs)
        entry = {"epoch": epoch + 1, "loss": loss_sum / len(train.labels), "train_accuracy": correct / max(total, 1),
                 "lr": float(optimiser.param_groups[0]["lr"]), "skipped_steps": skipped}
        if val is not None:
            entry["val_accuracy"], _ = evaluate_prepared(net, val, batch_size)
        score = entry.get("val_accuracy", entry["train_accuracy"])
        if score >= best_acc:
            best_acc, best_state = score, copy.deepcopy(net.state_dict())
        if average_last > 0 and epoch >= epochs - average_last:
            averaged, n_averaged = average_weights(averaged, n_averaged, net), n_averaged + 1
        history.append(entry)
        progress.info("epoch {epoch}: loss {loss:.4f}, train accuracy {train_accuracy:.3f}".format(**entry)
                      + (f", validation accuracy {entry['val_accuracy']:.3f}" if "val_accuracy" in entry else ""))
        if checkpoint is not None:
            checkpoint(_best_model(best_state, width, points_per_sample, epoch + 1, batch_size, lr, lr_decay,
                                   lr_step, seed, train_set, val_set, best_acc, synthesis_spec), history)
    if averaged is not None:
        net.load_state_dict(averaged)
        recompute_batchnorm(net, train, batch_size, rng)
        best_state = copy.deepcopy(net.state_dict())
        best_acc = evaluate_prepared(net, val if val is not None else train, batch_size)[0]  # as epochs score
        history.append({"averaged_epochs": n_averaged, "val_accuracy": best_acc})
        progress.info(f"weights averaged over the last {n_averaged} epochs: validation accuracy {best_acc:.3f}")
    model = _best_model(best_state, width, points_per_sample, epochs, batch_size, lr, lr_decay, lr_step, seed,
                        train_set, val_set, best_acc, synthesis_spec)
    model.metadata["training"]["averaged_epochs"] = n_averaged
    return model, history


def average_weights(averaged: Optional[Dict], n: int, net) -> Dict:
    """The running mean of the network's parameters over the snapshots seen (BatchNorm statistics
    are not averaged: they are recomputed for the averaged weights)."""
    state = net.state_dict()
    if averaged is None:
        return {k: v.detach().clone() for k, v in state.items()}
    for k, v in state.items():
        if v.is_floating_point() and "running_" not in k:
            averaged[k] += (v.detach() - averaged[k]) / (n + 1)
    return averaged


def recompute_batchnorm(net, data: PreparedRoofs, batch_size: int, rng) -> None:
    """BatchNorm running statistics as the cumulative mean over one augmented pass of the training
    roofs: an average of weights is a new network whose activations none of the snapshots' statistics fit."""
    import torch

    norms = [m for m in net.modules() if isinstance(m, torch.nn.BatchNorm1d)]
    momenta = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average
    net.train()
    with torch.no_grad():
        order = rng.permutation(len(data.labels))
        for s in range(0, len(order), batch_size):
            idx = order[s:s + batch_size]
            if len(idx) < 2:
                continue
            _batch_logits(net, data, idx, rng)
    for m, momentum in zip(norms, momenta):
        m.momentum = momentum
    net.eval()


def _best_model(state, width, points_per_sample, epochs, batch_size, lr, lr_decay, lr_step, seed,
                train_set, val_set, best_acc, synthesis_spec: Optional[RoofSynthesisSpec]) -> RoofShapeModel:
    from .network import RoofShapeNet

    net = RoofShapeNet(width=width)
    net.load_state_dict(state)
    net.eval()
    meta = model_metadata(width, points_per_sample, {
        "training": {"epochs": epochs, "batch_size": batch_size, "lr": lr, "lr_decay": lr_decay,
                     "lr_step": lr_step, "seed": seed, "n_train_roofs": len(train_set),
                     "n_val_roofs": len(val_set or []), "best_val_accuracy": best_acc,
                     "rgb_drop_probability": RGB_DROP_PROBABILITY, "scale_range": list(SCALE_RANGE)}})
    if synthesis_spec is not None:
        meta["synthesis_spec"] = synthesis_spec.as_dict()
    return RoofShapeModel(net, meta)


def roofs_from_labelled_points(xyz: np.ndarray, rgb: Optional[np.ndarray], cluster_id: np.ndarray,
                               labels: np.ndarray, points_per_roof: int = POINTS_PER_SAMPLE,
                               thinning_cell_m: float = F.THINNING_CELL_M) -> List:
    """Training roofs from a user's labelled cloud (fine-tuning on own roofs, or a synthesized set
    written by 'Synthesize training roofs'): each cluster, cut into tiles of at most points_per_roof
    points as inference does; points labelled outside 0..3 are left out."""
    from .inference import cluster_tiles

    keep = (np.asarray(cluster_id) >= 0) & (np.asarray(labels) < 4)
    roofs = []
    for cid in np.unique(cluster_id[keep]):  # loop over roofs
        idx = np.flatnonzero(keep & (cluster_id == cid))
        idx = idx[F.thin_to_density(xyz[idx], thinning_cell_m)]  # the density inference classifies at
        if len(idx) < 16:
            continue
        for tile in cluster_tiles(xyz[idx, :2], points_per_roof):
            sel = idx[tile]
            pts = xyz[sel] - np.array([*xyz[sel, :2].mean(axis=0), 0.0])
            roofs.append((pts, None if rgb is None else rgb[sel], np.asarray(labels[sel], np.uint8)))
    return roofs
