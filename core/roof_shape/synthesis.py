"""Training roofs (paper section 3.3): realistic roofs synthesized from flat roof patches, and the
"standard shape" baseline (ideal shapes plus Gaussian noise).

Realistic: a flat roof patch keeps its own noise; a rectangle cropped from it is bent into a cylinder
and a disc into a sphere, z' = z - h0 + g(x, y) with h0 the crop's mean height; sloped roofs come from
the same patch tilted into shed, gable or hip planes. Flat patches come from the caller (real lidar made
satellite-like, generated scenes) or are made here by the project's satellite-stereo model
(core.satellite_noise) on flat buildings with clutter (HVAC boxes, parapets) that must stay "flat".
1 to 3 simple roofs make a complex one; trees touching the roof and smeared ground are added.

Domain randomisation (issue 20): no single stereo pipeline is the network's world. Most realistic roofs
are seen by their own noise model, drawn between the training presets of core/synthetic/noise_models.py
(legacy, sharp, rough, smooth, pleiades; the held-out presets are never drawn from), and its matching
window and correlated noise act AFTER the roof is composed: a gable ridge rounded by the window is
still labelled sloped and a vault stays cylindrical, as a real stereo DSM shows them.
Curved roofs rise at least about 1/6 of their span (half-angle >= 38-40 degrees): a shallower bend
is within satellite noise of a flat roof, and such labels taught the network to call flat roofs curved.

Label choice for non-roof points merged into a cluster (tree crowns, smeared edges): the label of the
nearest roof point. Inference labels every cluster point, and the primitive fitting after it rejects
such outliers by distance; training them as their roof keeps them from flipping the roof's label.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy.spatial import cKDTree

from ..errors import RoofReconError
from ..synthetic.noise_models import NoiseModel
from ..synthetic.satellite_noise import (StereoArtefacts, correlated_noise, matching_window_heights,
                                         satellite_artefacts)
from .features import THINNING_TRAINING_CELLS_M, thin_to_density

FLAT, SLOPED, CYLINDRICAL, SPHERICAL = 0, 1, 2, 3
Range = Tuple[float, float]  # (low, high), drawn uniformly; counts (lo, hi) are inclusive


@dataclass(frozen=True)
class RoofSynthesisSpec:
    """What the training roofs are drawn from: every range and share of the synthesis, in metres,
    degrees and points per m2. A trained model's JSON holds it (`as_dict`), so the file says what it
    was trained on. The defaults are the shipped models' training data."""
    # Simple roofs. Sloped pitches: low-pitch roofs (sheds, industrial halls) are common and, under
    # satellite noise, the ones most easily taken for flat, so they get a share of their own.
    flat_drainage_slope_deg: Range = (0.0, 2.0)   # a drainage slope is still "flat"
    low_pitch_deg: Range = (6.0, 15.0)
    steep_pitch_deg: Range = (15.0, 50.0)
    low_pitch_share: float = 0.4
    sloped_kinds: Tuple[str, ...] = ("shed", "gable", "gable", "hip")   # drawn with equal odds
    # Half spans: a vault's half width, a dome's base radius, and the other shapes' half width.
    # Curved roofs span at least 10 m: vaults and domes cover halls, stations and shrines, and a
    # house-sized one is indistinguishable from a low gable or hip under satellite noise.
    vault_half_span_m: Range = (5.0, 14.0)
    dome_half_span_m: Range = (5.0, 16.0)
    plane_half_span_m: Range = (3.0, 12.0)
    length_per_width: Range = (1.0, 3.0)          # a rectangle's length over its width
    # Curved roofs rise at least about 1/6 of their span: a shallower bend is within satellite noise
    # of a flat roof, and such labels taught the network to call flat roofs curved.
    vault_half_angle_deg: Range = (38.0, 90.0)
    dome_half_angle_deg: Range = (40.0, 90.0)
    vault_bays: Tuple[int, ...] = (1, 1, 2, 3)    # side-by-side barrel vaults, drawn with equal odds ...
    min_half_width_for_bays_m: float = 6.0        # ... on rectangles wider than twice this
    dome_rim_m: float = 0.3                       # smeared rim kept around a dome's disc
    # Flat patches made here by the satellite-stereo model.
    density_per_m2: Range = (3.0, 10.0)
    building_height_m: Range = (4.0, 25.0)
    patch_margin_m: float = 4.0                   # ground around the roof that smearing reaches
    oversampling: float = 1.35                    # clean points per final point (the model drops some)
    grid_jitter_spacings: float = 0.3             # clean grid points moved up to this x the spacing
    clutter_share: float = 0.7                    # flat roofs with HVAC boxes or stair houses
    clutter_boxes: Tuple[int, int] = (1, 4)
    clutter_centre_share: float = 0.8             # box centres within this share of the half spans
    clutter_half_size_m: Range = (0.8, 3.5)
    clutter_height_m: Range = (0.5, 2.5)
    parapet_share: float = 0.35
    parapet_width_m: float = 0.6
    parapet_height_m: Range = (0.3, 1.2)
    noise_rms_m: Range = (0.1, 0.55)
    noise_correlation_length_m: Range = (1.5, 6.0)
    noise_white_share: Range = (0.2, 0.7)
    smear_m: Range = (0.0, 1.2)
    void_fraction: Range = (0.0, 0.06)
    sun_azimuth_deg: Range = (0.0, 360.0)
    sun_elevation_deg: Range = (35.0, 75.0)
    rim_min_height_share: float = 0.5             # smeared points above this x the roof height stay
    dropout_share: Range = (0.0, 0.3)             # share of the points dropped at random
    roof_colour: Range = (0.2, 0.8)               # per channel, one colour per roof ...
    colour_noise: float = 0.05                    # ... plus Gaussian noise per point
    shadow_darkening: float = 0.25
    # Domain randomisation: the stereo model of a whole realistic roof, drawn uniformly between the
    # training presets (white 0.04 sharp - 0.35 legacy, correlated 0.04 sharp - 0.35 smooth) and, for
    # the matching window, over the family of issue 20. Held-out presets stay outside: no walls seen,
    # densities from 3 points per m2, correlation lengths up to 2.5 m, voids up to 8 %.
    # realistic roofs seen so (the rest: their patch's noise only); 0, the default, is the data the shipped
    # weights were trained on; scripts/train_roof_shape.py --domain-randomisation trains with DOMAIN_RANDOMISATION
    composed_stereo_share: float = 0.0
    matching_window_m: Range = (0.0, 1.5)         # sigma of the window over the composed roof
    composed_white_noise_m: Range = (0.04, 0.35)
    composed_correlated_noise_m: Range = (0.04, 0.35)
    composed_correlation_length_m: Range = (1.5, 2.5)
    # The "standard shape" baseline: ideal flat rectangles plus white noise.
    standard_noise_m: Range = (0.05, 0.3)
    # Crops of the caller's flat patches.
    given_patch_share: float = 0.5                # simple roofs cut from a given patch when there are some
    crop_attempts: int = 4
    crop_fill_share: float = 0.95                 # a crop spans at most this share of its patch
    min_crop_half_span_m: float = 2.5
    min_crop_points: int = 30
    # Complex roofs.
    simple_roofs: Tuple[int, int] = (1, 3)
    min_simple_roof_points: int = 10
    turned_share: float = 0.3                     # later simple roofs turned at random (else aligned)
    offset_sizes: Range = (0.3, 0.9)              # distance of a later simple roof, in mean sizes
    base_height_m: Range = (-4.0, 6.0)            # height of a later simple roof over the first
    tree_share: float = 0.3                       # realistic roofs with tree crowns touching them
    trees: Tuple[int, int] = (1, 2)
    tree_radius_m: Range = (2.0, 5.0)
    tree_density_per_m2: Range = (3.0, 8.0)
    tree_top_quantile: Range = (0.2, 0.9)         # crown top at this quantile of the roof heights
    tree_crown_drop: float = 0.5                  # crown falls this x its radius to its rim
    tree_noise_m: float = 0.6
    tree_colour: Tuple[float, float, float] = (0.25, 0.4, 0.2)
    tree_colour_noise: float = 0.07
    # Training windows: thinned to about the network's density.
    thinning_cell_m: Range = THINNING_TRAINING_CELLS_M
    min_roof_points: int = 16

    def as_dict(self) -> Dict[str, Any]:
        """The spec as plain JSON values (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


DEFAULT_SPEC = RoofSynthesisSpec()
Roof = Tuple[np.ndarray, Optional[np.ndarray], np.ndarray]  # xyz, rgb or None, labels uint8
FlatPatch = Tuple[np.ndarray, Optional[np.ndarray]]        # xyz, rgb or None


@dataclass
class SimpleRoof:
    xyz: np.ndarray              # points in the complex roof's frame
    rgb: np.ndarray
    label: int
    inside: Callable[[np.ndarray], np.ndarray]   # xy -> bool, the footprint
    surface: Callable[[np.ndarray], np.ndarray]  # xy -> ideal roof height


# ---------- flat roof patches ----------

def _grid_points(half_w: float, half_l: float, density: float, rng, jitter_spacings: float) -> np.ndarray:
    s = 1.0 / np.sqrt(density)
    xs = np.arange(-half_w, half_w + 1e-9, s)  # (1e-9: the far edge is on the grid)
    ys = np.arange(-half_l, half_l + 1e-9, s)
    xy = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    return xy + rng.uniform(-jitter_spacings * s, jitter_spacings * s, xy.shape)


def realistic_flat_patch(half_w_m: float, half_l_m: float, rng, clutter: bool = True,
                         spec: RoofSynthesisSpec = DEFAULT_SPEC, height_noise: bool = True) -> FlatPatch:
    """A flat building roof (rectangle 2 half_w x 2 half_l, origin centred, z around 0) seen by the
    satellite-stereo model, with its smeared edge, voids, shadows and, optionally, HVAC boxes and a
    parapet. Points beyond the footprint are dropped except the smeared rim the roof bleeds into.
    height_noise False: no height noise (the composed roof gets it, `stereo_on_composed_roof`)."""
    density = rng.uniform(*spec.density_per_m2)
    height = rng.uniform(*spec.building_height_m)
    margin = spec.patch_margin_m
    xy = _grid_points(half_w_m + margin, half_l_m + margin, density * spec.oversampling, rng,
                      spec.grid_jitter_spacings)
    inside = (np.abs(xy[:, 0]) <= half_w_m) & (np.abs(xy[:, 1]) <= half_l_m)
    z = np.where(inside, height, 0.0)
    if clutter and rng.random() < spec.clutter_share:
        for _ in range(rng.integers(spec.clutter_boxes[0], spec.clutter_boxes[1] + 1)):  # HVAC boxes, stair houses
            c = rng.uniform([-half_w_m, -half_l_m], [half_w_m, half_l_m]) * spec.clutter_centre_share
            s = rng.uniform(*spec.clutter_half_size_m, 2)
            box = inside & (np.abs(xy[:, 0] - c[0]) < s[0]) & (np.abs(xy[:, 1] - c[1]) < s[1])
            z[box] += rng.uniform(*spec.clutter_height_m)
    if clutter and rng.random() < spec.parapet_share:
        rim = inside & ((half_w_m - np.abs(xy[:, 0]) < spec.parapet_width_m)
                        | (half_l_m - np.abs(xy[:, 1]) < spec.parapet_width_m))
        z[rim] += rng.uniform(*spec.parapet_height_m)
    noise_rms_m = rng.uniform(*spec.noise_rms_m)
    params = StereoArtefacts(
        noise_rms_m=noise_rms_m if height_noise else 0.0, correlation_length_m=rng.uniform(*spec.noise_correlation_length_m),
        white_share=rng.uniform(*spec.noise_white_share), smear_m=rng.uniform(*spec.smear_m),
        void_fraction=rng.uniform(*spec.void_fraction), sun_azimuth_deg=rng.uniform(*spec.sun_azimuth_deg),
        sun_elevation_deg=rng.uniform(*spec.sun_elevation_deg),
        density_variation=0.0)  # its random field degenerates on patches this small: thinned below
    clean = np.column_stack([xy, z])
    art = satellite_artefacts(clean, None, params, rng, target_points=int(len(xy) / spec.oversampling))
    pts = clean[art.index]
    pts[:, 2] = art.z
    keep = inside[art.index] | (pts[:, 2] > spec.rim_min_height_share * height)  # the rim that clusters pick up
    keep &= rng.random(len(pts)) < 1.0 - rng.uniform(*spec.dropout_share)
    pts = pts[keep]
    pts[:, 2] -= height
    base = rng.uniform(*spec.roof_colour, 3)
    rgb = np.clip(base + rng.normal(0, spec.colour_noise, (len(pts), 3))
                  - spec.shadow_darkening * art.in_shadow[keep, None], 0, 1)
    return pts, rgb.astype(np.float32)


def standard_flat_patch(half_w_m: float, half_l_m: float, rng, clutter: bool = False,
                        spec: RoofSynthesisSpec = DEFAULT_SPEC) -> FlatPatch:
    """The baseline: points drawn uniformly on an ideal flat rectangle plus Gaussian noise."""
    density = rng.uniform(*spec.density_per_m2)
    n = max(int(density * 4 * half_w_m * half_l_m), spec.min_simple_roof_points)
    xy = rng.uniform([-half_w_m, -half_l_m], [half_w_m, half_l_m], (n, 2))
    z = rng.normal(0.0, rng.uniform(*spec.standard_noise_m), n)
    rgb = np.clip(rng.uniform(*spec.roof_colour, 3) + rng.normal(0, spec.colour_noise, (n, 3)), 0, 1)
    return np.column_stack([xy, z]), rgb.astype(np.float32)


def _crop_from_given(patches: Sequence[FlatPatch], half_w: float, half_l: float, rng, spec: RoofSynthesisSpec):
    """A rectangle cut out of one of the caller's flat patches, centred at the origin, shrunk to fit
    the patch when needed: (xyz, rgb, half_w, half_l), or None."""
    for _ in range(spec.crop_attempts):
        xyz, rgb = patches[int(rng.integers(len(patches)))]
        lo, hi = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
        a = rng.uniform(0, np.pi)
        c, s = np.cos(a), np.sin(a)
        ext = np.array([abs(c) * half_w + abs(s) * half_l, abs(s) * half_w + abs(c) * half_l])
        shrink = min(1.0, spec.crop_fill_share * float(np.min((hi - lo) / (2 * ext))))
        if shrink * min(half_w, half_l) < spec.min_crop_half_span_m:
            continue
        hw, hl, ext = half_w * shrink, half_l * shrink, ext * shrink
        centre = rng.uniform(lo + ext, hi - ext)
        d = xyz[:, :2] - centre
        u = c * d[:, 0] + s * d[:, 1]
        v = -s * d[:, 0] + c * d[:, 1]
        sel = (np.abs(u) <= hw) & (np.abs(v) <= hl)
        if sel.sum() < spec.min_crop_points:
            continue
        out = np.column_stack([u[sel], v[sel], xyz[sel, 2] - xyz[sel, 2].mean()])
        return out, None if rgb is None else rgb[sel], hw, hl
    return None


def flat_roof_patches(xyz: np.ndarray, rgb: Optional[np.ndarray], building_id: np.ndarray,
                      roof_shape: np.ndarray, min_points: int = 150) -> List[FlatPatch]:
    """Flat roof patches for synthesis from a labelled cloud: the points of each building whose
    labelled roof points are all flat (a generated scene's truth, or labels from real geometry)."""
    patches = []
    for b in np.unique(building_id[building_id >= 0]):  # loop over buildings
        idx = np.flatnonzero(building_id == b)
        shapes = roof_shape[idx]
        shapes = shapes[shapes != 255]
        if len(idx) < min_points or len(shapes) == 0 or np.any(shapes != FLAT):
            continue
        pts = xyz[idx] - np.array([*xyz[idx, :2].mean(axis=0), np.median(xyz[idx, 2])])
        patches.append((pts, None if rgb is None else np.asarray(rgb[idx], np.float32)))
    return patches


# ---------- bending a flat patch into a shape: z' = z - h0 + g(x, y) ----------

def _roof_surface(label: int, half_w: float, half_l: float, rng,
                  spec: RoofSynthesisSpec) -> Callable[[np.ndarray], np.ndarray]:
    """g(x, y) in the simple roof's own frame (x across, y along), zero at the eaves."""
    if label == FLAT:
        t = np.tan(np.radians(rng.uniform(*spec.flat_drainage_slope_deg)))
        return lambda xy: t * (xy[:, 0] + half_w)
    if label == SLOPED:
        low, high = spec.low_pitch_deg if rng.random() < spec.low_pitch_share else spec.steep_pitch_deg
        t = np.tan(np.radians(rng.uniform(low, high)))
        kind = rng.choice(list(spec.sloped_kinds))
        if kind == "shed":
            return lambda xy: t * (xy[:, 0] + half_w)
        if kind == "gable":
            return lambda xy: t * (half_w - np.abs(xy[:, 0]))
        return lambda xy: t * np.minimum(half_w - np.abs(xy[:, 0]), half_l - np.abs(xy[:, 1]))
    if label == CYLINDRICAL:  # the rectangle's width is a chord of the cylinder's cross-section
        bays = int(rng.choice(list(spec.vault_bays))) if half_w > spec.min_half_width_for_bays_m else 1
        hb = half_w / bays
        r = hb / np.sin(np.radians(rng.uniform(*spec.vault_half_angle_deg)))
        across = lambda x: np.mod(x + half_w, 2 * hb) - hb
        return lambda xy: np.sqrt(np.maximum(r * r - across(xy[:, 0]) ** 2, 0)) - np.sqrt(r * r - hb ** 2)
    # spherical: the disc is a cap of the sphere
    r = half_w / np.sin(np.radians(rng.uniform(*spec.dome_half_angle_deg)))
    return lambda xy: np.sqrt(np.maximum(r * r - (xy ** 2).sum(1), 0)) - np.sqrt(r * r - half_w ** 2)


def synthesize_simple_roof(label: int, rng, source: str = "realistic",
                           flat_patches: Optional[Sequence[FlatPatch]] = None,
                           spec: RoofSynthesisSpec = DEFAULT_SPEC, patch_noise: bool = True) -> SimpleRoof:
    """One simple roof of the given shape in its own frame (origin at the footprint centre).
    patch_noise False: a patch made here has no height noise (the composed roof will get it)."""
    if label == SPHERICAL:
        half_w = half_l = rng.uniform(*spec.dome_half_span_m)
    else:
        half_w = rng.uniform(*(spec.vault_half_span_m if label == CYLINDRICAL else spec.plane_half_span_m))
        half_l = half_w * rng.uniform(*spec.length_per_width)
    patch = None
    if flat_patches and source == "realistic" and rng.random() < spec.given_patch_share:
        patch = _crop_from_given(flat_patches, half_w, half_l, rng, spec)
        if patch is not None:
            if label == SPHERICAL:
                half_l = half_w = min(patch[2], patch[3])
            else:
                half_w, half_l = patch[2], patch[3]
            patch = patch[:2]
    if patch is None:
        if source == "realistic":
            patch = realistic_flat_patch(half_w, half_l, rng, clutter=(label == FLAT), spec=spec,
                                         height_noise=patch_noise)
        else:
            patch = standard_flat_patch(half_w, half_l, rng, spec=spec)
    xyz, rgb = patch
    if rgb is None:
        rgb = np.full((len(xyz), 3), -1.0, np.float32)  # marks "no colour" through the merge
    if label == SPHERICAL:
        keep = (xyz[:, :2] ** 2).sum(1) <= (half_w + spec.dome_rim_m) ** 2  # the disc crop (plus smeared rim)
        xyz, rgb = xyz[keep], rgb[keep]
        inside = lambda xy, a=half_w: (xy ** 2).sum(1) <= a * a
    else:
        inside = lambda xy, a=half_w, b=half_l: (np.abs(xy[:, 0]) <= a) & (np.abs(xy[:, 1]) <= b)
    g = _roof_surface(label, half_w, half_l, rng, spec)
    # The smeared rim outside the footprint follows the eave height of its edge.
    edge_g = lambda xy: g(np.clip(xy, [-half_w, -half_l], [half_w, half_l]))
    return SimpleRoof(bend_flat_roof(xyz, edge_g, inside(xyz[:, :2])), rgb, label, inside, g)


def bend_flat_roof(xyz: np.ndarray, surface: Callable[[np.ndarray], np.ndarray],
                   crop: Optional[np.ndarray] = None) -> np.ndarray:
    """The paper's equation: each point (x, y, z) of a flat crop moves to (x, y, z - h0 + g(x, y)),
    h0 the mean height of the crop (`crop`: the points that define h0; default all), so the flat
    roof's own noise rides on the new shape."""
    xyz = np.asarray(xyz, dtype=np.float64)
    crop = np.ones(len(xyz), bool) if crop is None else crop
    h0 = xyz[crop, 2].mean() if crop.any() else 0.0
    bent = xyz.copy()
    bent[:, 2] = xyz[:, 2] - h0 + surface(xyz[:, :2])
    return bent


# ---------- complex roofs ----------

def _place(roof: SimpleRoof, angle: float, offset: np.ndarray, base_m: float) -> SimpleRoof:
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    xyz = roof.xyz.copy()
    xyz[:, :2] = roof.xyz[:, :2] @ rot.T + offset
    xyz[:, 2] += base_m
    to_local = lambda xy: (xy - offset) @ rot
    return SimpleRoof(xyz, roof.rgb, roof.label, lambda xy: roof.inside(to_local(xy)),
                      lambda xy: base_m + roof.surface(to_local(xy)))


def _tree_crowns(xyz: np.ndarray, rng, spec: RoofSynthesisSpec) -> np.ndarray:
    """Tree crowns touching the roof edge, at heights like the roof's: rough, noisy blobs."""
    out = []
    lo, hi = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
    for _ in range(rng.integers(spec.trees[0], spec.trees[1] + 1)):
        edge = rng.integers(4)
        t = rng.random()
        p = np.array([lo[0] + t * (hi[0] - lo[0]), lo[1] + t * (hi[1] - lo[1])])
        p[edge % 2] = (lo if edge < 2 else hi)[edge % 2]
        radius = rng.uniform(*spec.tree_radius_m)
        n = int(rng.uniform(*spec.tree_density_per_m2) * np.pi * radius ** 2)
        r = radius * np.sqrt(rng.random(n))
        a = rng.uniform(0, 2 * np.pi, n)
        top = np.quantile(xyz[:, 2], rng.uniform(*spec.tree_top_quantile))
        z = top - spec.tree_crown_drop * radius * (r / radius) ** 2 + rng.normal(0, spec.tree_noise_m, n)
        out.append(np.column_stack([p[0] + r * np.cos(a), p[1] + r * np.sin(a), z]))
    return np.concatenate(out)


def synthesize_complex_roof(rng, source: str = "realistic",
                            flat_patches: Optional[Sequence[FlatPatch]] = None,
                            spec: RoofSynthesisSpec = DEFAULT_SPEC) -> Roof:
    """spec.simple_roofs (1 to 3) simple roofs of random shapes, adjoining or overlapping (the higher
    surface wins)."""
    # (no draw at all when off: the default spec's roofs stay those of the shipped weights, bit for bit)
    stereo = (randomised_noise_model(rng, spec) if source == "realistic" and spec.composed_stereo_share > 0
              and rng.random() < spec.composed_stereo_share else None)
    parts: List[SimpleRoof] = []
    for _ in range(int(rng.integers(spec.simple_roofs[0], spec.simple_roofs[1] + 1))):
        simple = synthesize_simple_roof(int(rng.integers(4)), rng, source, flat_patches, spec,
                                        patch_noise=stereo is None)
        if len(simple.xyz) < spec.min_simple_roof_points:
            continue
        angle = rng.uniform(0, np.pi) if (not parts or rng.random() < spec.turned_share) else 0.0
        offset = np.zeros(2)
        if parts:
            ref = parts[0].xyz[:, :2]
            size = 0.5 * ((ref.max(0) - ref.min(0)).mean() + (simple.xyz[:, :2].max(0) - simple.xyz[:, :2].min(0)).mean())
            d = rng.uniform(0, 2 * np.pi)
            offset = ref.mean(axis=0) + size * rng.uniform(*spec.offset_sizes) * np.array([np.cos(d), np.sin(d)])
        parts.append(_place(simple, angle, offset, rng.uniform(*spec.base_height_m) if parts else 0.0))
    if not parts:
        return np.zeros((0, 3)), None, np.zeros(0, np.uint8)
    kept = []
    for i, part in enumerate(parts):
        keep = np.ones(len(part.xyz), bool)
        for j, other in enumerate(parts):
            if i != j:
                over = other.inside(part.xyz[:, :2])
                keep &= ~(over & (other.surface(part.xyz[:, :2]) > part.surface(part.xyz[:, :2])))
        kept.append(keep)
    xyz = np.concatenate([p.xyz[k] for p, k in zip(parts, kept)])
    rgb = np.concatenate([p.rgb[k] for p, k in zip(parts, kept)])
    labels = np.concatenate([np.full(int(k.sum()), p.label, np.uint8) for p, k in zip(parts, kept)])
    if stereo is not None:
        xyz = stereo_on_composed_roof(xyz, stereo, rng)
    if source == "realistic" and rng.random() < spec.tree_share and len(xyz):
        trees = _tree_crowns(xyz, rng, spec)
        _, near = cKDTree(xyz[:, :2]).query(trees[:, :2])
        green = np.clip(np.array(spec.tree_colour) + rng.normal(0, spec.tree_colour_noise, (len(trees), 3)), 0, 1)
        xyz = np.concatenate([xyz, trees])
        rgb = np.concatenate([rgb, np.where(rgb[near] < 0, -1.0, green).astype(np.float32)])
        labels = np.concatenate([labels, labels[near]])
    has_rgb = len(rgb) and rgb[:, 0].min() >= 0
    return xyz, (rgb if has_rgb else None), labels


# The domain randomisation of issue 20, as `--domain-randomisation` trains it: 80 % of the realistic roofs
# seen by their own noise model, voids up to the smooth preset's 8 %.
DOMAIN_RANDOMISATION = {"composed_stereo_share": 0.8, "void_fraction": (0.0, 0.08)}


def randomised_noise_model(rng, spec: RoofSynthesisSpec = DEFAULT_SPEC) -> NoiseModel:
    """A stereo pipeline drawn at random from the spec's domain-randomisation ranges (each field
    uniformly; the rest as in the legacy model): what one training roof or scene is seen by."""
    return NoiseModel(
        white_noise_m=rng.uniform(*spec.composed_white_noise_m),
        correlated_noise_m=rng.uniform(*spec.composed_correlated_noise_m),
        correlation_length_m=rng.uniform(*spec.composed_correlation_length_m),
        matching_window_m=rng.uniform(*spec.matching_window_m), edge_smear_m=rng.uniform(*spec.smear_m),
        density_per_m2=rng.uniform(*spec.density_per_m2), void_fraction=rng.uniform(*spec.void_fraction))


def stereo_on_composed_roof(xyz: np.ndarray, model: NoiseModel, rng) -> np.ndarray:
    """The composed roof as a stereo DSM of `model` shows it: the matching window rounds its ridges,
    eaves and the joins of its parts (labels stay: a rounded gable is still two planes), then white
    and correlated height noise bends its planes."""
    out = np.asarray(xyz, np.float64).copy()
    if len(out) == 0:
        return out
    out[:, 2] = matching_window_heights(out, model.matching_window_m)
    art = model.artefacts()
    out[:, 2] += correlated_noise(out[:, :2], art.noise_rms_m, art.correlation_length_m, art.white_share, rng)
    return out


def _window(roof: Roof, n_points: int, rng, spec: RoofSynthesisSpec) -> Roof:
    """At most n_points of the roof thinned to about the network's density: the nearest to a random
    point, like an inference tile."""
    keep = thin_to_density(roof[0], rng.uniform(*spec.thinning_cell_m))
    xyz, labels = roof[0][keep], roof[2][keep]
    rgb = None if roof[1] is None else roof[1][keep]
    if len(xyz) <= n_points:
        return xyz, rgb, labels
    centre = xyz[rng.integers(len(xyz)), :2]
    _, idx = cKDTree(xyz[:, :2]).query(centre, k=n_points)
    idx = np.sort(idx)
    return xyz[idx], None if rgb is None else rgb[idx], labels[idx]


def synthesize_training_roofs(n_roofs: int, seed: int, source: str = "realistic",
                              flat_patches: Optional[Sequence[FlatPatch]] = None,
                              points_per_roof: int = 512, spec: RoofSynthesisSpec = DEFAULT_SPEC) -> List[Roof]:
    """`n_roofs` labelled complex roofs (xyz centred near the origin, rgb or None, labels uint8),
    each at most `points_per_roof` points. source: "realistic" (bent flat patches) or "standard";
    spec: the ranges they are drawn from."""
    if source not in ("realistic", "standard"):
        raise RoofReconError(f"Unknown roof source '{source}': use 'realistic' or 'standard'")
    if n_roofs < 0 or points_per_roof < spec.min_roof_points:
        raise RoofReconError(f"Need n_roofs >= 0 and points_per_roof >= {spec.min_roof_points}")
    rng = np.random.default_rng(seed)
    roofs = []
    while len(roofs) < n_roofs:
        xyz, rgb, labels = _window(synthesize_complex_roof(rng, source, flat_patches, spec), points_per_roof, rng, spec)
        if len(xyz) < spec.min_roof_points:
            continue
        xyz = xyz - np.array([xyz[:, 0].mean(), xyz[:, 1].mean(), 0.0])
        roofs.append((xyz, rgb, labels.astype(np.uint8)))
    return roofs
