"""A family of satellite-stereo noise models, and named presets spanning what real pipelines produce.

Stereo pipelines differ in their matching window, in how strongly semi-global matching regularises
(correlated noise), in what they filter out (voids) and in the sensor's ground sampling distance
(density). `NoiseModel` names these with units; `artefacts()` turns one into the parameters of
core/synthetic/satellite_noise.py, which makes both the synthetic scene and satellite-like lidar.

Ranges the family covers (issue 20): white noise 0.02-0.35 m, correlated noise 0-0.4 m at a 1-4 m
scale, matching-window sigma 0-1.5 m, 2-10 points per m2, 0-25 % voids with shadows, walls seen or not.

Presets are measured with benchmarks/scene_statistics.py --presets (local roughness = RMS distance of
the neighbours within 1.5 m to their plane, median / 90th percentile; share of empty 1 m cells).
`HELD_OUT_PRESETS` must never be used to train or tune anything: they are how the robustness
benchmark sees whether the method generalises.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Dict, Optional, Union

import numpy as np

from ..errors import RoofReconError
from .satellite_noise import StereoArtefacts, degrade_to_satellite

SHARE_DIGITS = 12  # total RMS and white share rounded so that the legacy preset is today's scene bit for bit


@dataclass(frozen=True)
class NoiseModel:
    """How one stereo pipeline's cloud departs from the true surface (metres, degrees, points per m2)."""
    white_noise_m: float = 0.4 * np.sqrt(0.75)   # uncorrelated height noise per point (RMS)
    correlated_noise_m: float = 0.2              # smooth height error that bends planes (RMS)
    correlation_length_m: float = 1.5            # scale of the correlated part
    matching_window_m: float = 0.0               # sigma of the window smoothing the whole surface
    edge_smear_m: float = 0.5                    # blur length applied only at height jumps
    density_per_m2: float = 6.0
    void_fraction: float = 0.02                  # area share lost to matching failures
    void_size_m: float = 2.5
    shadow_void_share: float = 0.15              # share of the cast shadows lost
    sun_elevation_deg: float = 55.0              # lower sun, longer shadows
    noise_variation: float = 0.5                 # log-spread of the noise amplitude between areas
    blunder_share: float = 0.01                  # mismatched points far off the surface
    vegetation_noise_m: float = 0.7
    walls_seen: bool = False                     # off-nadir views see facades

    @property
    def noise_rms_m(self) -> float:
        return round(float(np.hypot(self.white_noise_m, self.correlated_noise_m)), SHARE_DIGITS)

    def with_noise_rms(self, noise_rms_m: float) -> "NoiseModel":
        """The same model with its total height noise scaled to `noise_rms_m` (white share kept)."""
        total = float(np.hypot(self.white_noise_m, self.correlated_noise_m))
        share = self.white_noise_m ** 2 / total ** 2 if total > 0 else 0.75
        return replace(self, white_noise_m=noise_rms_m * np.sqrt(share),
                       correlated_noise_m=noise_rms_m * np.sqrt(1.0 - share))

    def artefacts(self) -> StereoArtefacts:
        total_sq = self.white_noise_m ** 2 + self.correlated_noise_m ** 2
        white_share = round(self.white_noise_m ** 2 / total_sq, SHARE_DIGITS) if total_sq > 0 else 0.75
        return StereoArtefacts(
            noise_rms_m=self.noise_rms_m, correlation_length_m=self.correlation_length_m,
            white_share=white_share, vegetation_noise_m=self.vegetation_noise_m, smear_m=self.edge_smear_m,
            void_fraction=self.void_fraction, void_size_m=self.void_size_m,
            sun_elevation_deg=self.sun_elevation_deg, shadow_void_share=self.shadow_void_share,
            noise_variation=self.noise_variation, blunder_share=self.blunder_share,
            matching_window_m=self.matching_window_m)

    def check(self) -> "NoiseModel":
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name != "walls_seen" and not (np.isfinite(value) and value >= 0):
                raise RoofReconError(f"Noise model field {f.name} must be a number >= 0, got {value!r}")
        if not 0.5 <= self.density_per_m2 <= 100.0:
            raise RoofReconError(f"Point density must be between 0.5 and 100 points per m2, "
                                 f"got {self.density_per_m2}")
        if self.void_fraction >= 0.9 or self.shadow_void_share > 1.0:
            raise RoofReconError("Void fraction must be below 0.9 and the shadow void share at most 1")
        return self


LEGACY = NoiseModel()
"""Today's generator: 0.4 m total noise (three quarters of its variance white, the rest correlated at
1.5 m), edges smeared over 0.5 m, 6 points per m2, 2 % voids. Bit for bit the scenes of before the
noise models, for the same seed. Measured (150 m, seed 0): roughness 0.27 / 0.41 m."""

SHARP = NoiseModel(white_noise_m=0.04, correlated_noise_m=0.04, correlation_length_m=2.0,
                   matching_window_m=0.25, edge_smear_m=0.25, density_per_m2=7.0, void_fraction=0.01,
                   shadow_void_share=0.1, noise_variation=0.3, blunder_share=0.002)
"""A fine matching window (sigma 0.25 m) on a small GSD: weak white and correlated noise (0.04 m each,
correlated at 2 m), sharp ridges and eaves, 7 points per m2, 1 % voids. The easy case."""

ROUGH = NoiseModel(white_noise_m=0.25, correlated_noise_m=0.08, correlation_length_m=1.5,
                   matching_window_m=0.0, edge_smear_m=0.5, density_per_m2=3.5, void_fraction=0.02)
"""Like the legacy generator but sparser: white noise of 0.25 m, weak correlated noise (0.08 m at
1.5 m), edges smeared over 0.5 m, 3.5 points per m2, 2 % voids."""

SMOOTH = NoiseModel(white_noise_m=0.075, correlated_noise_m=0.35, correlation_length_m=2.0,
                    matching_window_m=1.2, edge_smear_m=0.0, density_per_m2=4.8, void_fraction=0.08,
                    noise_variation=0.3, blunder_share=0.002, vegetation_noise_m=0.3)
"""A wide matching window (sigma 1.2 m) with strong regularisation: ridges and eaves rounded, planes
bent by 0.35 m of noise correlated at 2 m, little white noise (0.075 m), 4.8 points per m2, 8 %
voids. Locally smooth (roughness about 0.08 / 0.12 m) yet far from planar: where the method fails."""

PLEIADES = NoiseModel(white_noise_m=0.22, correlated_noise_m=0.2, correlation_length_m=2.0,
                      matching_window_m=0.5, edge_smear_m=0.3, density_per_m2=3.8, void_fraction=0.022,
                      noise_variation=0.4, blunder_share=0.005)
"""Calibrated to a real Pleiades stereo cloud of central Toulouse: roughness 0.20 / 0.30 m, 3.8 points
per m2, 3 % of the 1 m cells empty. White noise 0.22 m, correlated 0.2 m at 2 m, window sigma 0.5 m."""

SPARSE_SHADOWED = NoiseModel(white_noise_m=0.12, correlated_noise_m=0.25, correlation_length_m=3.0,
                             matching_window_m=0.8, edge_smear_m=0.3, density_per_m2=2.2, void_fraction=0.15,
                             void_size_m=3.5, shadow_void_share=0.6, sun_elevation_deg=32.0,
                             noise_variation=0.5, blunder_share=0.01)
"""HELD OUT. A coarse-GSD pipeline under a low sun: 2.2 points per m2, 15 % voids and most cast
shadows lost, white 0.12 m, correlated 0.25 m at 3 m, window sigma 0.8 m."""

OBLIQUE_WALLS = NoiseModel(white_noise_m=0.03, correlated_noise_m=0.4, correlation_length_m=4.0,
                           matching_window_m=1.5, edge_smear_m=0.0, density_per_m2=9.0, void_fraction=0.05,
                           noise_variation=0.3, blunder_share=0.003, walls_seen=True)
"""HELD OUT. Off-nadir views matched with the widest window: facades seen, window sigma 1.5 m,
correlated noise 0.4 m at 4 m, almost no white noise (0.03 m), 9 points per m2, 5 % voids."""

PRESETS: Dict[str, NoiseModel] = {"legacy": LEGACY, "sharp": SHARP, "rough": ROUGH, "smooth": SMOOTH,
                                  "pleiades": PLEIADES, "sparse_shadowed": SPARSE_SHADOWED,
                                  "oblique_walls": OBLIQUE_WALLS}
DEFAULT_PRESET = "legacy"
HELD_OUT_PRESETS = ("sparse_shadowed", "oblique_walls")


def noise_model(model: Union[str, NoiseModel, None]) -> NoiseModel:
    """A NoiseModel from a preset name (None: the default) or a NoiseModel, checked."""
    if model is None:
        model = DEFAULT_PRESET
    if isinstance(model, NoiseModel):
        return model.check()
    if model not in PRESETS:
        raise RoofReconError(f"Unknown noise model {model!r}; presets are {', '.join(PRESETS)}")
    return PRESETS[model]


def degrade_with_noise_model(cloud, model: Union[str, NoiseModel, None] = None, seed: int = 0,
                             density_per_m2: Optional[float] = None):
    """Real lidar made satellite-like by one noise model (its density unless `density_per_m2`)."""
    m = noise_model(model)
    return degrade_to_satellite(cloud, seed=seed, density_per_m2=density_per_m2 or m.density_per_m2,
                                params=m.artefacts(), walls_seen=m.walls_seen)
