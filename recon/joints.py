"""Joint parameters from a part's rigid motion between the two states, and joint limits."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from recon.config import ReconConfig
from twin.geometry import make_transform, screw_from_motion


@dataclass
class JointEstimate:
    """axis (3,) unit, origin (3,) a point on the axis (m), value: angle (rad) or distance (m) canonical -> other."""

    axis: np.ndarray
    origin: np.ndarray
    value: float


def extract_joint(R: np.ndarray, T: np.ndarray, kind: str, centroid: np.ndarray) -> JointEstimate:
    """Type-specific joint from the motion ``x' = R x + T`` of a part (canonical -> other state).

    Revolute: axis and angle from the rotation vector; a point on the axis by least squares
    ((I - R) is singular along the axis), placed nearest the part's ``centroid``. The joint value
    is the rotation angle (positive about the returned axis). Prismatic: direction T / |T|, value |T|.
    """
    M = make_transform(R, T)
    if kind == "prismatic":
        dist = float(np.linalg.norm(T))
        axis = T / dist if dist > 1e-9 else np.array([0.0, 0.0, 1.0])
        return JointEstimate(axis=axis, origin=np.asarray(centroid, float).copy(), value=dist)
    d, o, angle, _ = screw_from_motion(M)
    o = o + np.dot(np.asarray(centroid) - o, d) * d
    return JointEstimate(axis=d, origin=o, value=float(angle))


def observed_limits(kind: str, value: float, cfg: ReconConfig) -> tuple[float, float]:
    """Limits that contain both observed states (0 and ``value``) with a margin on each side.

    The two observations bound the range from inside; beyond them nothing is known, so the range
    is widened by half the observed motion on each side (at least the configured margin) and a
    revolute range is kept within 2 pi.
    """
    lo, hi = min(0.0, value), max(0.0, value)
    span = hi - lo
    margin = max(0.5 * span, math.radians(cfg.limit_margin_deg) if kind == "revolute" else cfg.limit_margin_m)
    lo, hi = lo - margin, hi + margin
    if kind == "revolute" and hi - lo > 2 * math.pi:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - math.pi, mid + math.pi
    return lo, hi
