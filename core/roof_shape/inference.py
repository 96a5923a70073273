"""Roof shape segmentation of building clusters: every point of every cluster gets a shape and its
probability.

A cluster larger than the network's sample is covered by overlapping spatial tiles of a fixed point
budget (the nearest points to centres on a grid), and each point's softmax votes from all tiles that
hold it are averaged, weighted towards tile centres where the context is complete. (Danesfield drew
one 3,500-point sample per building whatever its size, leaving most points of large roofs unlabelled.)
"""
from __future__ import annotations

from contextlib import closing
from concurrent.futures import ThreadPoolExecutor, as_completed
from typing import List, Optional, Tuple

import numpy as np
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree

from ..errors import RoofReconError
from ..point_cloud import SHAPE_NONE
from ..progress import NO_PROGRESS, Progress
from . import features as F

MIN_CLUSTER_POINTS = 10
MIN_WIDTH_M = 0.5          # a cluster thinner than this in plan is a line or a wall, not a roof
TILE_OVERLAP = 1.4         # each point lies in about this many tiles
ONE_TILE_SHARE = 1.25      # a cluster up to this x the network's budget is one tile (no overlap needed)
MIN_TILE_WEIGHT = 0.05     # a tile's vote falls off from its centre to this at its edge
TILES_PER_BATCH = 16
SMOOTHING_PASSES = 2       # of vote averaging over the K_LARGE nearest neighbours


def _import_torch():
    try:
        import torch
    except ImportError as exc:
        raise RoofReconError("Roof shape segmentation needs PyTorch, which is not installed: "
                             "`pip install torch` (or the OS package, e.g. python3-torch)") from exc
    return torch


def degenerate_reason(xyz: np.ndarray) -> Optional[str]:
    """Why a cluster cannot carry a roof shape, or None."""
    if len(xyz) < MIN_CLUSTER_POINTS:
        return f"{len(xyz)} points (fewer than {MIN_CLUSTER_POINTS})"
    xy = xyz[:, :2] - xyz[:, :2].mean(axis=0)
    width = np.sqrt(max(np.linalg.eigvalsh(xy.T @ xy / len(xy))[0], 0.0))
    if width < MIN_WIDTH_M:
        return f"degenerate in plan ({width:.2f} m wide: a line or a vertical wall)"
    return None


def _equal_chunks(xy: np.ndarray, n_chunks: int) -> List[np.ndarray]:
    """Disjoint, compact chunks of nearly equal size: recursive splits across the longer side at
    the quantile that shares the chunk count out (a k-d tree with balanced leaves)."""
    out, stack = [], [(np.arange(len(xy)), n_chunks)]
    while stack:  # loop over chunks
        idx, m = stack.pop()
        if m <= 1:
            out.append(idx)
            continue
        pts = xy[idx]
        axis = int(np.argmax(pts.max(axis=0) - pts.min(axis=0)))
        m1 = m // 2
        order = idx[np.argsort(pts[:, axis], kind="stable")]
        cut = int(round(len(idx) * m1 / m))
        stack += [(order[:cut], m1), (order[cut:], m - m1)]
    return out


def cluster_tiles(xy: np.ndarray, budget: int) -> List[np.ndarray]:
    """Overlapping tiles (sorted index arrays of `budget` points) covering every point of a cluster:
    each disjoint chunk of about budget / TILE_OVERLAP points, plus the points nearest its centre
    up to the budget, so every point is voted on with context around it."""
    n = len(xy)
    if n <= int(ONE_TILE_SHARE * budget):
        return [np.arange(n)]
    chunks = _equal_chunks(xy, int(np.ceil(n * TILE_OVERLAP / budget)))
    tree = cKDTree(xy)
    _, near = tree.query(np.array([xy[c].mean(axis=0) for c in chunks]), k=budget)
    tiles = []
    for chunk, candidates in zip(chunks, np.atleast_2d(near)):  # loop over tiles
        extra = candidates[~np.isin(candidates, chunk)][:max(budget - len(chunk), 0)]
        tiles.append(np.sort(np.concatenate([chunk, extra])))
    return tiles


def _tile_weight(xy: np.ndarray) -> np.ndarray:
    d2 = ((xy - xy.mean(axis=0)) ** 2).sum(axis=1)
    return np.maximum(1.0 - d2 / max(float(d2.max()), 1e-9), MIN_TILE_WEIGHT)


def _turned(xyz: np.ndarray, angle_rad: float) -> np.ndarray:
    """The cluster turned about z by angle_rad (about its own origin)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return xyz @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def _tile_votes(torch, net, xyz, rgb, nbhd, budget) -> np.ndarray:
    """Softmax votes (n, 4) of the overlapping tiles covering the cluster, weighted towards tile centres."""
    n = len(xyz)
    tiles = cluster_tiles(xyz[:, :2], budget)
    members, weighted, weights = [], [], []
    for start in range(0, len(tiles), TILES_PER_BATCH):  # loop over batches of tiles
        batch = tiles[start:start + TILES_PER_BATCH]
        sfs = [F.sample_features(xyz, rgb, nbhd, t) for t in batch]
        feats = torch.from_numpy(np.stack([s.features for s in sfs]))
        knn = torch.from_numpy(np.stack([s.knn for s in sfs]))
        dil = torch.from_numpy(np.stack([s.knn_dilated for s in sfs]))
        with torch.inference_mode():
            prob = torch.softmax(net(feats, knn, dil), dim=-1).numpy()
        for t, p in zip(batch, prob):
            w = _tile_weight(xyz[t, :2])
            members.append(t)
            weighted.append(p * w[:, None])
            weights.append(w)
    members = np.concatenate(members)
    weighted = np.concatenate(weighted)
    total = np.bincount(members, weights=np.concatenate(weights), minlength=n)
    votes = np.column_stack([np.bincount(members, weights=weighted[:, k], minlength=n) for k in range(4)])
    return votes / np.maximum(total, 1e-12)[:, None]


def _segment_cluster(torch, net, xyz, rgb, budget, thinning_cell_m, views: int = 1) -> np.ndarray:
    """Averaged softmax votes (n, 4) of the tiles covering one cluster, classified at the training
    density: the points thinning drops take the votes of the kept point of their cell. With views > 1,
    also of the cluster turned by 360 / views deg steps about z: the network is not rotation
    invariant, and each turn thins and tiles the cluster anew, so each view sees other points in
    other contexts."""
    if views > 1:
        return sum(_segment_cluster(torch, net, _turned(xyz, 2.0 * np.pi * v / views), rgb, budget,
                                    thinning_cell_m) for v in range(views)) / views  # loop over views
    keep, owner = F.thinning_cells(xyz, thinning_cell_m)
    if len(keep) < len(xyz) and len(keep) >= MIN_CLUSTER_POINTS:
        votes = _segment_cluster(torch, net, xyz[keep], None if rgb is None else rgb[keep], budget, 0.0)
        return votes[owner]
    n = len(xyz)
    nbhd = F.cluster_neighbourhoods(xyz)
    votes = _tile_votes(torch, net, xyz, rgb, nbhd, budget)
    # Roofs are piecewise one shape: average votes over neighbours (a sparse product: no (n, k, 4) gather).
    k = nbhd.knn.shape[1]
    mean = csr_matrix((np.full(n * k, 1.0 / k), nbhd.knn.reshape(-1), np.arange(0, n * k + 1, k)), shape=(n, n))
    for _ in range(SMOOTHING_PASSES):
        votes = mean @ votes
    return votes


def _map_clusters(torch, classify, members, threads):
    """Yield (k, classify(members[k])) for every cluster, on `threads` threads of one torch thread
    each: clusters are small, and torch's own threads cost more than they give on 512-point tiles
    (numpy, scipy and torch release the GIL in the work that counts). A single cluster, or a single
    thread, runs here with torch on `threads` threads."""
    by_size = sorted(range(len(members)), key=lambda k: -len(members[k]))
    parallel = threads > 1 and len(members) > 1
    before = torch.get_num_threads()
    torch.set_num_threads(1 if parallel else threads)
    pool = ThreadPoolExecutor(max_workers=threads) if parallel else None
    try:
        if pool is None:
            for k in by_size:  # loop over clusters
                yield k, classify(members[k])
            return
        futures = {pool.submit(classify, members[k]): k for k in by_size}
        for future in as_completed(futures):  # loop over clusters
            yield futures[future], future.result()
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)  # a cancelled run stops after the running clusters
        torch.set_num_threads(before)


def segment_roof_shapes(xyz: np.ndarray, cluster_id: np.ndarray, rgb: Optional[np.ndarray] = None,
                        model=None, seed: int = 0, progress: Progress = NO_PROGRESS,
                        threads: Optional[int] = None, views: int = 1) -> Tuple[np.ndarray, np.ndarray]:
    """roof_shape (uint8, 0 flat, 1 sloped, 2 cylindrical, 3 spherical, 255 none) and roof_shape_prob
    (float32) per point. Points with cluster_id < 0, and clusters too small or degenerate, get 255.
    `seed` is part of the stage contract; tiling and the network in eval mode are deterministic, so
    the labels do not depend on it. `threads`: CPU threads (None: torch's setting); the labels do not
    depend on them either. `views`: the votes of the cluster turned about z this many times (in equal
    steps) are averaged, each view thinned and tiled anew (4: more accurate, 3 to 4 times the work)."""
    torch = _import_torch()
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    cluster_id = np.asarray(cluster_id).reshape(-1)
    if len(cluster_id) != len(xyz):
        raise RoofReconError(f"{len(cluster_id)} cluster ids for {len(xyz)} points")
    if not np.isfinite(xyz[cluster_id >= 0]).all():
        raise RoofReconError("Building points with NaN or infinite coordinates: remove them first")
    if rgb is not None:
        rgb = np.asarray(rgb, dtype=np.float32).reshape(-1, 3)
        if len(rgb) != len(xyz):
            raise RoofReconError(f"{len(rgb)} colours for {len(xyz)} points")
    if model is None:
        from .model_file import load_roof_shape_model
        model = load_roof_shape_model()
    from .network import FoldedRoofShapeNet
    model.net.eval()
    net = FoldedRoofShapeNet(model.net)
    threads = torch.get_num_threads() if threads is None else max(int(threads), 1)
    budget = model.points_per_sample
    thinning = model.thinning_cell_m
    shape = np.full(len(xyz), SHAPE_NONE, np.uint8)
    prob = np.zeros(len(xyz), np.float32)
    in_cluster = np.flatnonzero(cluster_id >= 0)
    order = in_cluster[np.argsort(cluster_id[in_cluster], kind="stable")]
    ids, starts = np.unique(cluster_id[order], return_index=True)
    members = np.split(order, starts[1:]) if len(order) else []

    def classify(idx):
        """(argmax, max) of one cluster's votes, or the reason it has no roof shape."""
        reason = degenerate_reason(xyz[idx])
        if reason is not None:
            return reason
        pts = xyz[idx] - xyz[idx].mean(axis=0)  # local frame: UTM offsets cost float32 precision
        votes = _segment_cluster(torch, net, pts, None if rgb is None else rgb[idx], budget, thinning, views)
        return votes.argmax(axis=1).astype(np.uint8), votes.max(axis=1).astype(np.float32)

    total = max(len(order), 1)
    done = 0
    # Largest clusters first, so one big building does not finish last on a single core.
    with closing(_map_clusters(torch, classify, members, threads)) as results:
        for k, result in results:
            idx = members[k]
            if isinstance(result, str):
                progress.info(f"Cluster {int(ids[k])}: no roof shape, {result}")
            else:
                shape[idx], prob[idx] = result
            done += len(idx)
            progress.update(done / total)
    return shape, prob
