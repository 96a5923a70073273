"""Curved against planar on geometric evidence: a rounded hip the network calls a dome becomes planes,
a dome stays a sphere, and the points take the shape of the primitive they end on."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from roofrecon.core.primitives.curved_or_planar import DOME_MIN_ROUNDNESS, plan_roundness
from roofrecon.core.primitives.fitting import fit_roof_primitives, fitted_roof_shape
from roofrecon.core.primitives.types import CYLINDER, PLANE, SPHERE, RoofPrimitive

OFFSET = np.array([500_000.0, 6_600_000.0, 40.0])
SPHERICAL, CYLINDRICAL, SLOPED = 3, 2, 1


def _uniform(rng, n, shape):
    if shape == "disc":
        r, t = 7.0 * np.sqrt(rng.random(n)), rng.random(n) * 2 * np.pi
        return np.column_stack([r * np.cos(t), r * np.sin(t)])
    half = {"square": (6.0, 6.0), "oblong": (10.0, 5.0)}[shape]
    return rng.uniform(-np.array(half), half, (n, 2))


@pytest.mark.parametrize("shape,low,high", [("disc", DOME_MIN_ROUNDNESS, 1.0), ("square", 0.75, 0.92),
                                            ("oblong", 0.60, 0.80)])
def test_plan_roundness_tells_a_dome_s_disc_from_a_hip_s_rectangle(shape, low, high):
    xy = _uniform(np.random.default_rng(1), 900, shape)
    assert low <= plan_roundness(xy + OFFSET[:2], OFFSET[:2] + [0.3, -0.2]) <= high


def rounded_hip(known_roofs, seed, window_m=1.2, hip=True):
    """A 14 x 11 m hip (or gable) roof seen through a stereo matching window of window_m (sigma):
    ridges, hips and eaves rounded, as the smooth satellite noise models do."""
    xyz, _, _, _ = known_roofs.gable_wings([(0.0, 0.0, 14.0, 11.0, 6.0, 30.0, hip, False)], 6.0, 0.05, seed, False)
    cell = 0.25
    lo = xyz[:, :2].min(axis=0) - 4.0
    ij = np.floor((xyz[:, :2] - lo) / cell).astype(int)
    shape = tuple(ij.max(axis=0) + int(8.0 / cell))
    dsm, hits = np.full(shape, 6.0 - 3.0), np.zeros(shape)  # the ground beside the eaves is lower
    np.maximum.at(hits, (ij[:, 0], ij[:, 1]), 1.0)
    dsm[ij[:, 0], ij[:, 1]] = xyz[:, 2]
    filled = ndimage.grey_closing(dsm, size=3)  # gaps between points take their neighbours' height
    blurred = ndimage.gaussian_filter(filled, window_m / cell)
    out = xyz.copy()
    out[:, 2] = blurred[ij[:, 0], ij[:, 1]] + known_roofs.correlated_noise(xyz[:, :2], 0.1, 2.0,
                                                                           np.random.default_rng(seed))
    return out


def test_a_rounded_hip_the_network_calls_a_dome_becomes_sloped_planes(known_roofs):
    xyz = rounded_hip(known_roofs, 3) + OFFSET
    shape = np.full(len(xyz), SPHERICAL)
    pid, prims = fit_roof_primitives(xyz, np.zeros(len(xyz), int), shape, seed=4)
    assert prims and all(p.kind == PLANE for p in prims), [p.kind for p in prims]
    assert all(p.extra.get("replaces") == SPHERE and p.extra["plan_roundness"] < DOME_MIN_ROUNDNESS
               for p in prims if p.extra)
    labels = fitted_roof_shape(shape, pid, prims)
    assert np.mean(labels[pid >= 0] == SLOPED) == 1.0 and (pid >= 0).mean() > 0.7


@pytest.mark.parametrize("prob,planar", [(0.45, True), (0.95, False)])
def test_a_rounded_gable_taken_for_a_vault_becomes_planes_when_the_network_doubts_it(known_roofs, prob, planar):
    xyz = rounded_hip(known_roofs, 2, window_m=1.5, hip=False) + OFFSET
    shape = np.full(len(xyz), CYLINDRICAL)
    pid, prims = fit_roof_primitives(xyz, np.zeros(len(xyz), int), shape, seed=1,
                                     roof_shape_prob=np.full(len(xyz), prob, np.float32))
    kinds = {p.kind for p in prims}
    assert kinds == ({PLANE} if planar else {CYLINDER}), kinds
    if planar:
        assert all(p.extra["replaces"] == CYLINDER and p.extra["network_probability"] == pytest.approx(prob)
                   for p in prims if p.extra)
        assert np.mean(fitted_roof_shape(shape, pid, prims)[pid >= 0] == SLOPED) == 1.0


def test_a_dome_keeps_its_sphere_and_records_its_roundness(known_roofs):
    rng = np.random.default_rng(5)
    xy = _uniform(rng, int(6 * np.pi * 49), "disc")
    xyz = np.column_stack([xy, 2.0 + np.sqrt(100.0 - np.sum(xy ** 2, axis=1))])
    xyz[:, 2] += known_roofs.correlated_noise(xy, 0.2, 3.0, rng)
    pid, prims = fit_roof_primitives(xyz + OFFSET, np.zeros(len(xyz), int), np.full(len(xyz), SPHERICAL))
    assert [p.kind for p in prims] == [SPHERE]
    assert prims[0].extra["plan_roundness"] >= DOME_MIN_ROUNDNESS and prims[0].extra["choice"] == SPHERE


def test_points_take_their_primitive_s_shape_with_ids_from_0_and_sparse():
    def prim(pid, shape):
        return RoofPrimitive(pid, 0, PLANE, shape, {"normal": np.array([0.0, 0.0, 1.0]), "d": 0.0}, 1, 0.0)

    network = np.array([3, 3, 2, 1, 0, 3, 1], np.uint8)
    pid = np.array([0, 0, 7, -1, 7, -1, 7])
    out = fitted_roof_shape(network, pid, [prim(0, 1), prim(7, 0)])
    # curved to planar: the plane decides; flat against sloped stays the network's (the last point)
    assert out.tolist() == [1, 1, 0, 1, 0, 3, 1] and out.dtype == np.uint8
    assert fitted_roof_shape(network, pid, []).tolist() == network.tolist()
