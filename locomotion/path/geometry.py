"""The ground path: path JSON validated and turned into a dense curve on the ground plane.

A polyline's corners are rounded with circular arcs (CORNER_RADIUS leg lengths, shrunk where the
segments are short); `"smooth": true` runs a centripetal Catmull-Rom through the points instead.
Either is sampled every SAMPLE_SPACING leg lengths, and a GroundPath answers positions and
tangents by arc length, continuing straight past its ends.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from locomotion.errors import PathError
from locomotion.gait.rig import BodyMeasures
from locomotion.path._json import finite_number

CORNER_RADIUS = 2.0       # leg lengths: polyline corners are rounded at this radius where segments allow
SAMPLE_SPACING = 0.02     # leg lengths between dense path samples


@dataclass(frozen=True)
class GroundPath:
    """A ground-plane curve by dense samples: `samples` (M, 3) with the up component 0, `arc` (M,) cumulative
    arc length from 0 to `length`, clip units. Beyond the ends it continues straight along the end tangents."""

    samples: np.ndarray
    arc: np.ndarray
    up_axis: int

    @property
    def length(self) -> float:
        return float(self.arc[-1])

    def _end_tangents(self) -> tuple[np.ndarray, np.ndarray]:
        t = np.gradient(self.samples, self.arc, axis=0)
        return unit(t[0]), unit(t[-1])

    def tangent(self, s: np.ndarray) -> np.ndarray:
        """(N, 3) unit tangents at arc lengths s (N,)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        t = np.gradient(self.samples, self.arc, axis=0)
        out = np.stack([np.interp(s, self.arc, t[:, a]) for a in range(3)], axis=-1)
        return unit(out)

    def position(self, s: np.ndarray) -> np.ndarray:
        """(N, 3) points at arc lengths s (N,), extrapolated straight past the ends."""
        s = np.asarray(s, dtype=float)
        inside = np.clip(s, 0.0, self.length)
        out = np.stack([np.interp(inside, self.arc, self.samples[:, a]) for a in range(3)], axis=-1)
        first, last = self._end_tangents()
        out += np.minimum(s, 0.0)[:, None] * first + np.maximum(s - self.length, 0.0)[:, None] * last
        return out



def make_path(spec: dict, body: BodyMeasures, corner_radius: float = CORNER_RADIUS) -> GroundPath:
    """A GroundPath from path JSON {"points": [[a, b], ...], "units": "clip"|"leg", "smooth": bool}."""
    raw, units, smooth = path_points(spec)
    points = raw * (body.leg_length if units == "leg" else 1.0)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9 * body.leg_length])
    points = points[keep]
    if len(points) < 2:
        raise PathError("path has zero length: all points coincide")
    spacing = SAMPLE_SPACING * body.leg_length
    dense = _catmull_rom(points, spacing) if smooth else _rounded_polyline(points, corner_radius * body.leg_length,
                                                                           spacing)
    samples = np.zeros((len(dense), 3))
    a, b = body.ground_axes
    samples[:, a], samples[:, b] = dense[:, 0], dense[:, 1]
    steps = np.linalg.norm(np.diff(samples, axis=0), axis=1)
    samples = samples[np.concatenate([[True], steps > 1e-12])]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(samples, axis=0), axis=1))])
    return GroundPath(samples, arc, body.up_axis)


def path_points(spec: dict) -> tuple[np.ndarray, str, bool]:
    """The (P, 2) points, units and smoothing of path JSON, validated (PathError says what is wrong)."""
    if not isinstance(spec, dict):
        raise PathError(f"path must be an object with 'points', got {type(spec).__name__}")
    unknown = set(spec) - {"points", "units", "smooth"}
    if unknown:
        raise PathError(f"path: unknown field(s) {', '.join(sorted(map(str, unknown)))}")
    raw = spec.get("points")
    if not isinstance(raw, list) or len(raw) < 2:
        raise PathError("path 'points' must be a list of at least two [a, b] pairs")
    for k, p in enumerate(raw):
        if not isinstance(p, (list, tuple)) or len(p) != 2 or not all(finite_number(v) for v in p):
            raise PathError(f"path point {k}: expected [a, b] with two finite numbers, got {p!r}"[:200])
    units = spec.get("units", "clip")
    if units not in ("clip", "leg"):
        raise PathError(f"path 'units' must be 'clip' or 'leg', got {units!r}")
    smooth = spec.get("smooth", False)
    if not isinstance(smooth, bool):
        raise PathError(f"path 'smooth' must be true or false, got {smooth!r}")
    return np.asarray(raw, dtype=float).reshape(-1, 2), units, smooth


def _catmull_rom(points: np.ndarray, spacing: float) -> np.ndarray:
    """Centripetal Catmull-Rom through (P, 2) points (ends padded by reflection), densely sampled."""
    padded = np.vstack([2 * points[0] - points[1], points, 2 * points[-1] - points[-2]])
    pieces = []
    for i in range(1, len(padded) - 2):
        p0, p1, p2, p3 = padded[i - 1:i + 3]
        t0 = 0.0
        t1 = t0 + np.linalg.norm(p1 - p0) ** 0.5
        t2 = t1 + np.linalg.norm(p2 - p1) ** 0.5
        t3 = t2 + np.linalg.norm(p3 - p2) ** 0.5
        count = max(8, int(np.ceil(np.linalg.norm(p2 - p1) / spacing)))
        t = np.linspace(t1, t2, count, endpoint=False)[:, None]
        a1 = (t1 - t) / (t1 - t0) * p0 + (t - t0) / (t1 - t0) * p1
        a2 = (t2 - t) / (t2 - t1) * p1 + (t - t1) / (t2 - t1) * p2
        a3 = (t3 - t) / (t3 - t2) * p2 + (t - t2) / (t3 - t2) * p3
        b1 = (t2 - t) / (t2 - t0) * a1 + (t - t0) / (t2 - t0) * a2
        b2 = (t3 - t) / (t3 - t1) * a2 + (t - t1) / (t3 - t1) * a3
        pieces.append((t2 - t) / (t2 - t1) * b1 + (t - t1) / (t2 - t1) * b2)
    pieces.append(points[-1:])
    return np.vstack(pieces)


def _rounded_polyline(points: np.ndarray, radius: float, spacing: float) -> np.ndarray:
    """Polyline through (P, 2) points with each corner replaced by a circular arc of `radius`, shrunk so
    that an arc takes at most half of either neighbouring segment."""
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    out = [points[:1]]
    for i in range(1, len(points) - 1):
        into = (points[i] - points[i - 1]) / lengths[i - 1]
        out_of = (points[i + 1] - points[i]) / lengths[i]
        turn = float(np.arctan2(into[0] * out_of[1] - into[1] * out_of[0], np.dot(into, out_of)))
        if abs(turn) < 1e-6:
            continue
        half = np.tan(abs(turn) / 2)
        reach = min(radius * half, 0.5 * lengths[i - 1], 0.5 * lengths[i])
        r = reach / half
        start = points[i] - into * reach
        normal = np.array([-into[1], into[0]]) * np.sign(turn)
        centre = start + normal * r
        count = max(4, int(np.ceil(r * abs(turn) / spacing)))
        angles = np.linspace(0.0, turn, count + 1)
        offset = start - centre
        cos, sin = np.cos(angles)[:, None], np.sin(angles)[:, None]
        arc = centre + cos * offset + sin * np.stack([-offset[1], offset[0]])[None]
        out.append(arc)
    out.append(points[-1:])
    return _densify(np.vstack(out), spacing)


def _densify(points: np.ndarray, spacing: float) -> np.ndarray:
    """The (P, 2) polyline with its long straight pieces cut into steps of at most `spacing`."""
    steps = np.maximum(np.ceil(np.linalg.norm(np.diff(points, axis=0), axis=1) / spacing).astype(int), 1)
    pieces = [points[k] + (points[k + 1] - points[k]) * (np.arange(n) / n)[:, None] for k, n in enumerate(steps)]
    return np.vstack(pieces + [points[-1:]])


def unit(v: np.ndarray) -> np.ndarray:
    """Vectors along the last axis scaled to unit length (zero vectors stay zero)."""
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
