"""The SVO mix, in one place: r = cos(phi) r_ego + sin(phi) r_ped (phi in degrees).

The reward, dqn-svo's relabelling, the training log and every result row mix the two terms
with ``svo_mix``; it takes floats, numpy arrays or torch tensors (an angle per row)."""

from __future__ import annotations

import math

import numpy as np


def svo_mix(r_ego, r_ped, angle_deg):
    """cos(phi) r_ego + sin(phi) r_ped at `angle_deg`: a float, an array, or a tensor (torch's own
    cos and sin, on the tensor's device)."""
    if isinstance(angle_deg, (int, float)):
        phi = math.radians(angle_deg)
        return math.cos(phi) * r_ego + math.sin(phi) * r_ped
    if isinstance(angle_deg, np.ndarray | np.generic):
        phi = np.radians(angle_deg)
        return np.cos(phi) * r_ego + np.sin(phi) * r_ped
    if hasattr(angle_deg, "deg2rad"):  # a torch tensor
        phi = angle_deg.deg2rad()
        return phi.cos() * r_ego + phi.sin() * r_ped
    return svo_mix(np.asarray(r_ego), np.asarray(r_ped), np.asarray(angle_deg, dtype=np.float64))  # a list
