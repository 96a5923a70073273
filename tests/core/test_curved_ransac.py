"""RANSAC for cylinders (barrel vaults) and spheres (domes) on noisy roofs with known shape."""
from __future__ import annotations

import numpy as np
import pytest

from roofrecon.core.primitives.curved_ransac import curved_ransac
from roofrecon.core.neighbourhood import estimate_normals
from roofrecon.core.primitives.parameters import RansacParameters
from roofrecon.core.primitives.fitting import fit_roof_primitives

OFFSET = np.array([300_000.0, 4_000_000.0, 20.0])


def vault(known_roofs, seed, radius=8.0, chord=10.0, length=24.0, azimuth_deg=35.0, noise=0.3):
    """Barrel vault: axis horizontal at azimuth, axis at z = 5, upper arc of the given chord."""
    rng = np.random.default_rng(seed)
    n = int(6 * length * chord)
    u, v = rng.uniform(-length / 2, length / 2, n), rng.uniform(-chord / 2, chord / 2, n)
    a = np.radians(azimuth_deg)
    axis = np.array([np.cos(a), np.sin(a), 0.0])
    xy = np.outer(u, axis[:2]) + np.outer(v, [-axis[1], axis[0]])
    xyz = np.column_stack([xy, 5.0 + np.sqrt(radius ** 2 - v ** 2)])
    xyz[:, 2] += known_roofs.correlated_noise(xy, noise, 3.0, rng)
    return xyz, axis


def dome(known_roofs, seed, radius=10.0, plan_radius=7.0, noise=0.3):
    rng = np.random.default_rng(seed)
    n = int(6 * np.pi * plan_radius ** 2)
    r, t = plan_radius * np.sqrt(rng.random(n)), rng.random(n) * 2 * np.pi
    xy = np.column_stack([r * np.cos(t), r * np.sin(t)])
    xyz = np.column_stack([xy, 2.0 + np.sqrt(radius ** 2 - r ** 2)])
    xyz[:, 2] += known_roofs.correlated_noise(xy, noise, 3.0, rng)
    return xyz


@pytest.mark.parametrize("radius,chord", [(8.0, 10.0), (4.0, 7.0)])
def test_cylinder_axis_radius_and_extent(known_roofs, radius, chord):
    xyz, axis = vault(known_roofs, 1, radius, chord)
    pid, prims = fit_roof_primitives(xyz + OFFSET, np.zeros(len(xyz)), np.full(len(xyz), 2))
    assert len(prims) == 1 and prims[0].kind == "cylinder" and prims[0].roof_shape == 2
    p = prims[0].params
    assert abs(p["radius"] - radius) / radius < 0.1
    assert abs(np.dot(p["axis_dir"], axis)) > np.cos(np.radians(3.0))
    assert abs(p["t_max"] - p["t_min"] - 24.0) < 1.5
    assert (pid == 0).mean() > 0.9
    # the axis lies 5 m + offset high under the vault's centre line
    q = np.asarray(p["axis_point"]) - OFFSET
    assert abs(q[2] - 5.0) < 0.1 * radius
    assert np.linalg.norm(q[:2] - np.dot(q[:2], axis[:2]) * axis[:2]) < 0.5
    # the surface model gives the vault's height back
    z = prims[0].height_at((xyz + OFFSET)[:, :2]) - OFFSET[2]
    assert np.nanmedian(np.abs(z - (5.0 + np.sqrt(radius ** 2 - 0.0)))) < 3.0


def test_sphere_centre_and_radius(known_roofs):
    xyz = dome(known_roofs, 2)
    pid, prims = fit_roof_primitives(xyz + OFFSET, np.zeros(len(xyz)), np.full(len(xyz), 3))
    assert len(prims) == 1 and prims[0].kind == "sphere"
    p = prims[0].params
    assert abs(p["radius"] - 10.0) / 10.0 < 0.1
    assert np.linalg.norm(np.asarray(p["center"]) - OFFSET - [0.0, 0.0, 2.0]) < 1.5
    assert (pid == 0).mean() > 0.9 and prims[0].rmse_m < 0.4


def test_radius_bounds_and_rejected_points_go_to_the_planar_path(known_roofs):
    # a flat roof labelled cylindrical: no cylinder within the radius bounds fits, a plane does
    flat, _, _, _ = known_roofs.gable_wings([(0.0, 0.0, 16.0, 10.0, 6.0, 0.0, False, False)], 6.0, 0.2, 0, False)
    params = RansacParameters(max_radius_m=30.0)
    pid, prims = fit_roof_primitives(flat, np.zeros(len(flat)), np.full(len(flat), 2), params=params)
    assert [p.kind for p in prims] == ["plane"]
    assert (pid == 0).mean() > 0.9
    xyz, _ = vault(known_roofs, 3, radius=8.0)
    labels, found = curved_ransac(xyz - xyz.mean(axis=0), estimate_normals(xyz, 16), "cylinder",
                                  RansacParameters(min_radius_m=12.0, max_radius_m=40.0))
    assert all(12.0 <= f["radius"] <= 40.0 for f in found)


def test_plain_and_multicue_curved_are_deterministic(known_roofs):
    xyz = dome(known_roofs, 4)
    local = xyz - xyz.mean(axis=0)
    normals = estimate_normals(local, 16)
    for weighted in (True, False):
        a, fa = curved_ransac(local, normals, "sphere", RansacParameters(), seed=5, weighted=weighted)
        b, fb = curved_ransac(local, normals, "sphere", RansacParameters(), seed=5, weighted=weighted)
        assert np.array_equal(a, b) and fa[0]["radius"] == fb[0]["radius"]
        assert abs(fa[0]["radius"] - 10.0) < 1.0


def test_a_dome_across_a_flat_roof_does_not_cut_it_in_two(known_roofs):
    rng = np.random.default_rng(7)
    flat = np.column_stack([rng.uniform(-12, 12, 1700), rng.uniform(-6, 6, 1700)])
    flat = flat[np.hypot(flat[:, 0], flat[:, 1]) > 6.5]  # the dome's disc spans the roof's width
    flat = np.column_stack([flat, 8.0 + known_roofs.correlated_noise(flat, 0.2, 3.0, rng)])
    cap = dome(known_roofs, 8, radius=8.0, plan_radius=6.5, noise=0.2)
    cap = cap + [0.0, 0.0, 8.0 - 2.0 - np.sqrt(8.0 ** 2 - 6.5 ** 2)]
    xyz = np.concatenate([flat, cap])
    shape = np.r_[np.zeros(len(flat), int), np.full(len(cap), 3)]
    pid, prims = fit_roof_primitives(xyz, np.zeros(len(xyz)), shape)
    assert sorted(p.kind for p in prims) == ["plane", "sphere"]
    plane = next(p for p in prims if p.kind == "plane")
    assert np.mean(pid[:len(flat)] == plane.primitive_id) > 0.9


def test_a_barely_bent_roof_is_a_plane_not_a_vault(known_roofs):
    # a 40 m radius over a 10 m chord rises 0.3 m, the noise level: the points labelled cylindrical
    # go back to the planar path (also how a big shallow cylinder over several vaults is refused)
    xyz, _ = vault(known_roofs, 3, radius=40.0, chord=10.0)
    pid, prims = fit_roof_primitives(xyz + OFFSET, np.zeros(len(xyz), int), np.full(len(xyz), 2), seed=3)
    assert [p.kind for p in prims] == ["plane"]
    assert np.mean(pid >= 0) > 0.8


def test_a_domes_smeared_base_is_part_of_the_dome_and_two_vaults_stay_two(known_roofs):
    from roofrecon.core.primitives.curved_ransac import same_roof

    dome_model = (np.array([0.0, 0.0, 3.0]), 2.6)
    # smoothing drags a small dome's rim down the walls, and a lower sphere of about the same centre fits it
    assert same_roof("sphere", (np.array([0.1, -0.05, 0.1]), 2.9), [dome_model]) == 0
    assert same_roof("sphere", (np.array([8.0, 0.0, 3.0]), 2.6), [dome_model]) == -1
    vault_model = (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.0]), 6.0)
    eave = (np.array([0.99, 0.1, 0.0]), np.array([5.0, 2.0, -1.0]), 7.0)
    beside = (np.array([1.0, 0.0, 0.0]), np.array([3.0, 8.5, 0.0]), 6.0)
    across = (np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 0.0]), 6.0)
    assert same_roof("cylinder", eave, [vault_model]) == 0
    assert same_roof("cylinder", beside, [vault_model]) == -1
    assert same_roof("cylinder", across, [vault_model]) == -1
    # two vaults side by side are two roofs
    a, axis = vault(known_roofs, 5, radius=6.0, chord=8.0, length=20.0, azimuth_deg=0.0, noise=0.1)
    b = a + [0.0, 8.5, 0.0]
    pid, prims = fit_roof_primitives(np.concatenate([a, b]) + OFFSET, np.zeros(2 * len(a)), np.full(2 * len(a), 2))
    assert sum(p.kind == "cylinder" for p in prims) == 2


def test_every_bay_of_a_shed_of_six_vaults_is_a_cylinder(known_roofs):
    # each bay holds a sixth of the points, under the share a second vault needs, but 120 m2 of roof
    bays = [vault(known_roofs, 20 + i, radius=4.5, chord=8.0, length=15.0, azimuth_deg=0.0, noise=0.2)[0]
            + [0.0, 8.0 * i, 0.0] for i in range(6)]
    xyz = np.concatenate(bays) + OFFSET
    bay = np.repeat(np.arange(6), [len(b) for b in bays])
    pid, prims = fit_roof_primitives(xyz, np.zeros(len(xyz)), np.full(len(xyz), 2), seed=3)
    cylinders = {p.primitive_id for p in prims if p.kind == "cylinder"}
    assert len(cylinders) == 6
    for i in range(6):  # one cylinder per bay, holding most of it
        ids, counts = np.unique(pid[bay == i], return_counts=True)
        assert ids[np.argmax(counts)] in cylinders and counts.max() > 0.8 * np.sum(bay == i)
    # and the shed is a closed LoD2.2 solid under six vaults (it was an LoD1.2 block)
    from affine import Affine
    from roofrecon.core.models.building_model import build_building_models, solid_is_closed
    from roofrecon.core.raster import Raster

    dtm = Raster(np.full((80, 60), OFFSET[2], np.float32), Affine(1.0, 0, OFFSET[0] - 20, 0, -1.0, OFFSET[1] + 60))
    faces, models = build_building_models(xyz, np.zeros(len(xyz)), pid, prims, dtm)
    assert models[0].lod == "2.2" and solid_is_closed(models[0].surfaces["2.2"]), models[0].reason
    assert sorted(f.primitive_id for f in faces) == sorted(cylinders)

LIDAR = dict(distance_threshold_m=0.15, sigma_dis_m=0.1, max_plane_mse_m2=0.01, min_points=50)


def pyramid_roof(known_roofs, seed):
    """A 16 m square hip roof at 25 degrees seen by lidar (2 cm noise): the curved fit takes part of
    it for a sphere (rmse ~6 cm)."""
    xyz, _, _, _ = known_roofs.gable_wings([(0.0, 0.0, 16.0, 16.0, 6.0, 25.0, True, False)], 10.0, 0.02, seed, False)
    return xyz


def test_a_clean_hip_roof_taken_for_a_dome_is_fitted_with_planes(known_roofs):
    xyz = pyramid_roof(known_roofs, 2)
    params = RansacParameters(**LIDAR)
    pid, prims = fit_roof_primitives(xyz + OFFSET, np.zeros(len(xyz)), np.full(len(xyz), 3), params=params)
    assert [p.kind for p in prims] == ["plane"] * 4 and (pid >= 0).mean() > 0.9
    assert {p.roof_shape for p in prims} == {1}      # sloped planes, though the points stay labelled spherical


@pytest.mark.parametrize("noise", [0.02, 0.3])
def test_planes_explain_a_hip_better_than_a_sphere_but_not_a_dome(known_roofs, noise):
    from roofrecon.core.primitives.fitting import planes_explain_better

    params = RansacParameters(**LIDAR) if noise < 0.1 else RansacParameters()
    roof = dome(known_roofs, 4, noise=noise)
    _, fitted = curved_ransac(roof, estimate_normals(roof, params.normal_neighbours), "sphere", params)
    assert len(fitted) == 1
    assert planes_explain_better(roof, fitted[0]["rmse_m"], params, 0, "hierarchical") is None
    if noise < 0.1:  # the hip under the same sphere-sized RMSE: four planes at ~1 cm
        seg = planes_explain_better(pyramid_roof(known_roofs, 2), 0.064, params, 0, "hierarchical")
        assert seg is not None and len(seg.normals) == 4


@pytest.mark.parametrize("noise", [0.02, 0.3])
def test_a_dome_stays_a_sphere_however_clean(known_roofs, noise):
    xyz = dome(known_roofs, 4, noise=noise)
    params = RansacParameters(**LIDAR) if noise < 0.1 else RansacParameters()
    pid, prims = fit_roof_primitives(xyz + OFFSET, np.zeros(len(xyz)), np.full(len(xyz), 3), params=params)
    assert [p.kind for p in prims] == ["sphere"] and (pid == 0).mean() > 0.9


def test_refit_jacobian_is_least_squares_own():
    """The batched forward differences of the curved refits are least_squares' default '2-point'
    Jacobian to the last bit (the refits' results must not change when their cost does)."""
    from scipy.optimize._numdiff import approx_derivative

    from roofrecon.core.primitives.curved_ransac import forward_difference_jacobian

    rng = np.random.default_rng(3)
    xyz = rng.normal(size=(500, 3)) * 5.0

    def residuals(x):  # (P, 4) spheres -> (P, 500)
        return np.linalg.norm(xyz[None] - x[:, None, :3], axis=2) - x[:, 3:4]

    for x in (np.array([0.3, -2.0, 1e-9, 7.0]), np.array([0.0, 0.0, -0.0, 1.5])):
        f = residuals(x[None])[0]
        expected = approx_derivative(lambda y: residuals(y[None])[0], x, method="2-point", f0=f)
        assert np.array_equal(forward_difference_jacobian(residuals, x, f), expected)
