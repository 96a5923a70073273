"""Per-plane quality of a roof segmentation against truth (ISPRS benchmark style).

A true plane and a fitted primitive match when each covers at least `overlap` of the other's
points (so a match is one-to-one for overlap >= 0.5). Completeness = matched true planes / true
planes, correctness = matched primitives / primitives: under-segmentation costs completeness,
over-segmentation costs correctness.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SegmentationQuality:
    n_true: int
    n_fitted: int
    found: int              # true planes matched by a fitted primitive
    correct: int            # fitted primitives matched by a true plane
    over_segmented: int     # true planes that are the main truth of two or more fitted primitives
    under_segmented: int    # fitted primitives that hold two or more true planes almost whole
    matches: np.ndarray     # (M, 2) pairs (true label, fitted label) with mutual >= overlap coverage

    @property
    def completeness(self) -> float:
        return self.found / self.n_true if self.n_true else 1.0

    @property
    def correctness(self) -> float:
        return self.correct / self.n_fitted if self.n_fitted else 1.0


def segmentation_quality(true_labels: np.ndarray, fitted_labels: np.ndarray, overlap: float = 0.5,
                         min_true_points: int = 1, ignore_unlabelled: bool = False) -> SegmentationQuality:
    """Completeness/correctness and over/under-segmentation of fitted labels (-1 = none) vs truth.

    ignore_unlabelled: fitted primitives lying mostly (>= overlap) on points without a true plane
    (roof clutter the truth does not model) are left out of the count instead of being wrong.
    """
    t = np.asarray(true_labels).astype(np.int64)
    f = np.asarray(fitted_labels).astype(np.int64)
    t_ids, t_inv = np.unique(t, return_inverse=True)
    f_ids, f_inv = np.unique(f, return_inverse=True)
    table = np.zeros((len(t_ids), len(f_ids)), np.int64)
    np.add.at(table, (t_inv.reshape(-1), f_inv.reshape(-1)), 1)
    t_size = table.sum(axis=1)
    f_size = table.sum(axis=0)
    t_keep = (t_ids >= 0) & (t_size >= min_true_points)
    f_keep = f_ids >= 0
    if ignore_unlabelled and np.any(t_ids < 0):
        f_keep &= table[t_ids < 0].sum(axis=0) < overlap * table.sum(axis=0)
    cover_t = table / np.maximum(t_size[:, None], 1)   # share of each true plane in each fitted one
    cover_f = table / np.maximum(f_size[None, :], 1)   # share of each fitted primitive from each truth
    sub = np.ix_(t_keep, f_keep)
    ct, cf = cover_t[sub], cover_f[sub]
    mutual = (ct >= overlap) & (cf >= overlap)
    found = int(mutual.any(axis=1).sum()) if ct.size else 0
    correct = int(mutual.any(axis=0).sum()) if cf.size else 0
    over = int(((cf >= overlap).sum(axis=1) >= 2).sum()) if cf.size else 0
    under = int(((ct >= overlap).sum(axis=0) >= 2).sum()) if ct.size else 0
    ti, fi = np.nonzero(mutual) if ct.size else (np.zeros(0, int),) * 2
    matches = np.stack([t_ids[t_keep][ti], f_ids[f_keep][fi]], axis=1) if len(ti) else np.zeros((0, 2), int)
    return SegmentationQuality(int(t_keep.sum()), int(f_keep.sum()), found, correct, over, under, matches)
