"""Procedural surface textures (wood, paint, brushed metal, tiles, plaster) and colour palettes.

Every image is an RGB uint8 array of shape (H, W, 3) drawn from the passed
``rng``; textures give optical-flow trackers and detectors features to hold on to.
"""

from __future__ import annotations

import cv2
import numpy as np

TEXTURE_PX = 256  # side of generated object textures [px]

# Base colours, RGB in [0, 1].
WOODS = {
    "oak": (0.72, 0.53, 0.32),
    "walnut": (0.42, 0.27, 0.16),
    "birch": (0.86, 0.74, 0.56),
    "cherry": (0.62, 0.34, 0.22),
}
PAINTS = {
    "white": (0.92, 0.92, 0.90),
    "cream": (0.90, 0.86, 0.76),
    "light_grey": (0.75, 0.76, 0.77),
    "anthracite": (0.25, 0.26, 0.28),
    "sage": (0.58, 0.66, 0.56),
    "navy": (0.20, 0.26, 0.40),
    "sky": (0.62, 0.74, 0.84),
    "terracotta": (0.72, 0.42, 0.32),
}
APPLIANCE = {
    "white": (0.94, 0.94, 0.93),
    "stainless": (0.74, 0.75, 0.76),
    "black": (0.13, 0.13, 0.14),
    "silver": (0.82, 0.83, 0.85),
}
HANDLE_METALS = {
    "chrome": (0.80, 0.81, 0.83),
    "black": (0.08, 0.08, 0.09),
    "brass": (0.76, 0.60, 0.30),
    "steel": (0.60, 0.61, 0.63),
}


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cells: int) -> np.ndarray:
    """Value noise in [-1, 1] of the given shape, `cells` random values per side, bicubic upsampled."""
    small = rng.uniform(-1.0, 1.0, size=(cells, cells)).astype(np.float32)
    return np.clip(cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC), -1.0, 1.0)


def _to_uint8(rgb01: np.ndarray) -> np.ndarray:
    return np.clip(rgb01 * 255.0, 0, 255).astype(np.uint8)


def wood(rng: np.random.Generator, base: tuple[float, float, float], size: int = TEXTURE_PX) -> np.ndarray:
    """Wood grain: fine, slightly wavy lines along the image x axis, fibre noise, slow tone changes.

    Shape (size, size, 3).
    """
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    warp = 0.035 * _smooth_noise(rng, (size, size), 3)
    freq = rng.uniform(10.0, 16.0)
    phase = 2 * np.pi * freq * (y + warp + 0.01 * np.sin(2 * np.pi * rng.uniform(0.5, 2.0) * x))
    rings = np.abs(np.sin(phase)) ** 0.6
    fibre = cv2.blur(rng.normal(0.0, 1.0, size=(size, size)).astype(np.float32), (15, 1))  # along x
    shade = 0.80 + 0.14 * rings + 0.06 * fibre + 0.06 * _smooth_noise(rng, (size, size), 5)
    return _to_uint8(np.asarray(base, np.float32)[None, None, :] * shade[..., None])


def planks(rng: np.random.Generator, base: tuple[float, float, float], n: int = 4, size: int = 512) -> np.ndarray:
    """Floorboards: `n` rows of wood planks per image, staggered butt joints and dark seams."""
    img = np.empty((size, size, 3), np.uint8)
    px = size // n
    for i in range(n):
        tint = np.asarray(base) * (1.0 + rng.uniform(-0.08, 0.08))
        row = wood(rng, tuple(np.clip(tint, 0, 1)), size)[:px]
        shift = int(rng.integers(size))
        img[i * px:(i + 1) * px] = np.roll(row, shift, axis=1)
        img[i * px:i * px + 2] = (img[i * px:i * px + 2] * 0.45).astype(np.uint8)
        img[i * px:(i + 1) * px, shift:shift + 2] = (img[i * px:(i + 1) * px, shift:shift + 2] * 0.45).astype(np.uint8)
    return img


def painted(rng: np.random.Generator, base: tuple[float, float, float], size: int = 128,
            grain: float = 0.05) -> np.ndarray:
    """Painted or plastic surface: flat colour with fine speckle and slow blotches. Shape (size, size, 3)."""
    speckle = cv2.GaussianBlur(rng.normal(0.0, 1.0, size=(size, size)).astype(np.float32), (3, 3), 0.7)
    shade = 1.0 + grain * speckle + 0.6 * grain * _smooth_noise(rng, (size, size), 12)
    return _to_uint8(np.asarray(base, np.float32)[None, None, :] * shade[..., None])


def brushed_metal(rng: np.random.Generator, base: tuple[float, float, float], size: int = 128) -> np.ndarray:
    """Brushed metal: streaks along the image x axis. Shape (size, size, 3)."""
    streak = cv2.blur(rng.normal(0.0, 1.0, size=(size, size)).astype(np.float32), (31, 1))
    shade = 1.0 + 0.12 * streak + 0.03 * _smooth_noise(rng, (size, size), 4)
    return _to_uint8(np.asarray(base, np.float32)[None, None, :] * shade[..., None])


def tiles(rng: np.random.Generator, base: tuple[float, float, float], n: int = 4, size: int = 512,
          grout: tuple[float, float, float] = (0.55, 0.55, 0.53)) -> np.ndarray:
    """Square tiles, n x n per image, each slightly different in shade and mottled, with grout lines."""
    px = size // n
    img = np.empty((size, size, 3), np.float32)
    for i in range(n):
        for j in range(n):
            tint = 1.0 + rng.uniform(-0.06, 0.06)
            mottle = 1.0 + 0.05 * _smooth_noise(rng, (px, px), 3) + 0.05 * _smooth_noise(rng, (px, px), 16)
            img[i * px:(i + 1) * px, j * px:(j + 1) * px] = np.asarray(base) * tint * mottle[..., None]
    img *= (1.0 + 0.04 * rng.normal(0.0, 1.0, size=(size, size)))[..., None]
    g = max(2, size // 128)
    for k in range(n):
        img[k * px:k * px + g, :] = grout
        img[:, k * px:k * px + g] = grout
    return _to_uint8(img)


def plaster(rng: np.random.Generator, base: tuple[float, float, float], size: int = 256) -> np.ndarray:
    """Wall plaster: soft mottling plus fine grain, enough texture for feature tracking."""
    shade = (1.0 + 0.06 * _smooth_noise(rng, (size, size), 8) + 0.06 * _smooth_noise(rng, (size, size), 32)
             + 0.03 * rng.normal(0.0, 1.0, size=(size, size)))
    return _to_uint8(np.asarray(base, np.float32)[None, None, :] * shade[..., None])


def stone(rng: np.random.Generator, base: tuple[float, float, float], size: int = 256) -> np.ndarray:
    """Speckled stone (countertops): dark and light flecks on a mottled base."""
    img = plaster(rng, base, size).astype(np.float32) / 255.0
    flecks = rng.uniform(size=(size, size))
    img[flecks > 0.97] *= 0.55
    img[flecks < 0.03] = np.minimum(img[flecks < 0.03] * 1.35, 1.0)
    return _to_uint8(cv2.GaussianBlur(img, (3, 3), 0.6))


def pick(rng: np.random.Generator, palette: dict[str, tuple[float, float, float]]) -> tuple[str, tuple]:
    """Pick one (name, rgb) entry of a palette."""
    names = sorted(palette)
    name = names[int(rng.integers(len(names)))]
    return name, palette[name]
