"""The fall test: one definition for the metrics and the segmented evaluation (JAX) and the long
replay (numpy)."""

from __future__ import annotations

import numpy as np

__all__ = ["fallen"]


def fallen(torso_height, torso_pitch, h0, height_ratio: float, max_pitch: float, xp=np):
    """Whether each sample has fallen: the hip axis below ``height_ratio`` of its start height
    ``h0``, the torso pitched beyond ``max_pitch`` (rad) either way, or a non-finite height (a
    simulator blow-up). Arrays of one shape (``h0`` broadcast); ``xp`` is ``numpy`` or
    ``jax.numpy``."""
    return ((torso_height < height_ratio * h0) | (xp.abs(torso_pitch) > max_pitch)
            | ~xp.isfinite(torso_height))
