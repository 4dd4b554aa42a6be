"""Ego-frame geometry: world (highway-env, y drawn downwards) -> ego frame (x forward, y left), angle wrapping.

The ego frame is the mirror image of highway-env's world frame that makes "y left" true on screen;
relative headings follow the same convention: positive = pointing to the ego's left.
"""

from __future__ import annotations

import math

import numpy as np

def clamp(value: float, bound: float) -> float:
    """`value` limited to [-bound, bound] (python floats)."""
    return min(max(value, -bound), bound)


def clip_in_place(x: np.ndarray, bound: float) -> np.ndarray:
    """np.clip(x, -bound, bound) in place, without np.clip's dispatch overhead (x is a fresh array)."""
    np.minimum(x, bound, out=x)
    np.maximum(x, -bound, out=x)
    return x


def wrap_to_pi(angle: np.ndarray | float) -> np.ndarray | float:
    """`angle` [rad] (a number or an array) wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


class EgoFrame:
    """World (highway-env, y drawn downwards) -> ego frame (x forward, y left) for one ego pose."""

    def __init__(self, x: float, y: float, heading: float) -> None:
        self.heading = float(heading)
        self.cos, self.sin = c, s = math.cos(heading), math.sin(heading)
        # origin and the row-vector form of x_e = dx cos + dy sin, y_e = dx sin - dy cos (a rotation and a
        # mirror: y left), from one array
        pose = np.array([[x, y], [c, s], [s, -c]], dtype=np.float64)
        self.origin, self.rotation = pose[0], pose[1:]  # [2], [2, 2]
        self.offset_array = self.origin @ self.rotation  # [2] m
        self.offset: tuple[float, float] = tuple(self.offset_array.tolist())  # (the same, python floats)

    def points(self, xy: np.ndarray) -> np.ndarray:
        """[..., 2] world positions [m] -> [..., 2] ego-frame positions [m]."""
        return xy @ self.rotation - self.offset_array

    def xy(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World x, y arrays [m] -> ego-frame x, y arrays (as `points`, on separate contiguous coordinates:
        numpy's broadcasting over a trailing axis of 2 is several times slower)."""
        return x * self.cos + y * self.sin - self.offset_array[0], x * self.sin - y * self.cos - self.offset_array[1]

    def xy_stacked(self, xy: np.ndarray, out: np.ndarray) -> np.ndarray:
        """World x, y stacked on the first axis [2, ...] -> ego-frame x, y into `out` [2, ...]: the operations of
        `xy` (x cos + y sin - o_x and x sin + y (-cos) - o_y, which is x sin - y cos - o_y exactly) in three
        numpy calls (cheaper on small arrays; on large ones `xy` is faster)."""
        ones = (1,) * (xy.ndim - 1)
        prod = xy[None] * self.rotation.reshape(2, 2, *ones)  # [out coord, in coord, ...]
        np.add(prod[:, 0], prod[:, 1], out=out)
        out -= self.offset_array.reshape(2, *ones)
        return out

    def vectors(self, vxy: np.ndarray) -> np.ndarray:
        """[..., 2] world vectors (e.g. velocities [m/s]) -> ego-frame vectors."""
        return vxy @ self.rotation

    def headings(self, heading: np.ndarray) -> np.ndarray:
        """World headings [rad] -> headings relative to the ego, positive = to the ego's left."""
        if not isinstance(heading, np.ndarray):
            return -wrap_to_pi(np.asarray(heading) - self.heading)
        rel = heading - self.heading  # (the same operations as wrap_to_pi, in place)
        rel += np.pi
        rel %= 2 * np.pi
        rel -= np.pi
        return np.negative(rel, out=rel)  # (not pi - rel: that is +0 where -(rel - pi) is -0)
