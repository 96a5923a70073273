"""Terrain, trees, cars and material colours of the synthetic scene (scene-local coordinates)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Tuple

import numpy as np

# Roof materials: terracotta, dark tiles, concrete, white membrane, slate, metal, copper, brown.
ROOF_MATERIALS = np.array([
    [0.70, 0.36, 0.26], [0.30, 0.30, 0.33], [0.72, 0.71, 0.67], [0.88, 0.88, 0.85],
    [0.36, 0.41, 0.48], [0.60, 0.62, 0.66], [0.36, 0.60, 0.50], [0.50, 0.38, 0.29],
], dtype=np.float64)
ASPHALT = np.array([0.33, 0.33, 0.35])
SOIL = np.array([0.56, 0.48, 0.37])
GRASS = np.array([0.36, 0.50, 0.26])
FOLIAGE = np.array([0.20, 0.38, 0.16])
CLUTTER = np.array([0.62, 0.62, 0.63])
WATER = np.array([0.16, 0.25, 0.30])
GLASS = np.array([0.25, 0.32, 0.38])


@dataclass
class Terrain:
    """Gentle slope plus a few broad hills and hollows."""
    base_m: float
    gradient: Tuple[float, float]
    hills: np.ndarray  # (k, 4): x, y, amplitude_m, sigma_m

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        z = self.base_m + self.gradient[0] * x + self.gradient[1] * y
        for hx, hy, amp, sigma in self.hills:
            z = z + amp * np.exp(-((x - hx) ** 2 + (y - hy) ** 2) / (2.0 * sigma ** 2))
        return z


def make_terrain(size_m: float, rng: np.random.Generator) -> Terrain:
    slope = rng.uniform(0.005, 0.025)
    direction = rng.uniform(0, 2 * np.pi)
    k = 3
    hills = np.column_stack([
        rng.uniform(0, size_m, k), rng.uniform(0, size_m, k),
        rng.uniform(-3.0, 6.0, k) * min(1.0, size_m / 300.0),
        rng.uniform(0.12, 0.3, k) * size_m,
    ])
    return Terrain(float(rng.uniform(90.0, 140.0)), (slope * np.cos(direction), slope * np.sin(direction)), hills)


@dataclass
class Tree:
    x: float
    y: float
    crown_radius_m: float
    top_m: float        # above ground
    crown_base_m: float
    colour: np.ndarray


def make_tree(x: float, y: float, rng: np.random.Generator, top_m: float = None) -> Tree:
    top = float(rng.uniform(5.0, 14.0)) if top_m is None else float(top_m)
    colour = np.clip(FOLIAGE * rng.uniform(0.75, 1.3) + rng.normal(0, 0.03, 3), 0, 1)
    return Tree(float(x), float(y), float(rng.uniform(2.0, 5.0)), top, top * float(rng.uniform(0.3, 0.55)), colour)


def crown_height(tree: Tree, x: np.ndarray, y: np.ndarray, ground_z: np.ndarray) -> np.ndarray:
    """Ellipsoidal crown surface (absolute height); -inf outside the crown."""
    d2 = ((x - tree.x) ** 2 + (y - tree.y) ** 2) / tree.crown_radius_m ** 2
    cap = np.sqrt(np.maximum(1.0 - d2, 0.0))
    return np.where(d2 <= 1.0, ground_z + tree.crown_base_m + (tree.top_m - tree.crown_base_m) * cap, -np.inf)


def road_distance(x: np.ndarray, y: np.ndarray, cell_m: float) -> np.ndarray:
    """Distance to the nearest street of the layout grid (streets run along the cell borders)."""
    dx = np.abs((x + 0.5 * cell_m) % cell_m - 0.5 * cell_m)
    dy = np.abs((y + 0.5 * cell_m) % cell_m - 0.5 * cell_m)
    return np.minimum(dx, dy)


def ground_colour(x: np.ndarray, y: np.ndarray, cell_m: float, field: np.ndarray) -> np.ndarray:
    """Asphalt on streets, a soil/grass mix elsewhere driven by a smooth field in [-inf, inf]."""
    grass_share = np.clip(0.5 + 0.6 * field, 0, 1)[:, None]
    colour = grass_share * GRASS + (1 - grass_share) * SOIL
    street = (road_distance(x, y, cell_m) < 4.0)[:, None]
    return np.where(street, ASPHALT, colour)


def car_boxes(centres: List[Tuple[float, float]], angle: float, rng: np.random.Generator):
    """Cars as (cx, cy, angle, half_length, half_width, height, colour)."""
    cars = []
    for cx, cy in centres:
        colour = rng.uniform(0.1, 0.9, 3) if rng.random() < 0.6 else np.full(3, rng.uniform(0.1, 0.9))
        cars.append((cx, cy, angle, 2.2, 0.9, 1.5, colour))
    return cars


def in_box(x, y, cx, cy, angle, half_l, half_w):
    c, s = np.cos(angle), np.sin(angle)
    u = (x - cx) * c + (y - cy) * s
    v = -(x - cx) * s + (y - cy) * c
    return (np.abs(u) <= half_l) & (np.abs(v) <= half_w)


def lambert_shade(surface: np.ndarray, cell_m: float, sun_azimuth_deg: float, sun_elevation_deg: float):
    """Brightness from the surface normal and the sun (0.55 facing away .. 1.15 facing the sun)."""
    gy, gx = np.gradient(surface, cell_m)  # rows grow southwards on the raster
    normal = np.stack([-gx, gy, np.ones_like(surface)], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    az, el = np.radians(sun_azimuth_deg), np.radians(sun_elevation_deg)
    sun = np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])
    return 0.55 + 0.6 * np.clip(normal @ sun, 0, 1)
