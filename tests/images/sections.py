"""Helpers of the resampling tests: rigid mountings and a textured section image."""

from __future__ import annotations

import numpy as np


def rigid(angle_deg: float, shift, centre=(0.0, 0.0)) -> np.ndarray:
    """3x3: turn by `angle_deg` about `centre`, then shift by `shift`."""
    a = np.radians(angle_deg)
    rotation = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    m = np.eye(3)
    m[:2, :2] = rotation
    m[:2, 2] = np.asarray(centre, float) + np.asarray(shift, float) - rotation @ np.asarray(centre, float)
    return m


def texture(rows: int = 120, cols: int = 160) -> np.ndarray:
    """A smooth grey image (so bilinear resampling is close to exact) on a dark border."""
    yy, xx = np.mgrid[0:rows, 0:cols]
    image = 120 + 60 * np.sin(xx / 9.0) * np.cos(yy / 7.0) + 40 * np.sin((xx + 2 * yy) / 17.0)
    image[:10], image[-10:], image[:, :10], image[:, -10:] = 0, 0, 0, 0
    return np.clip(image, 0, 255).astype(np.uint8)
