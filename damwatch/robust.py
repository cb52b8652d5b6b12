"""Robust statistics shared by the stages (the GCP snooping, the surface's spread, the
seepage criterion): one constant, one value."""

from __future__ import annotations

__all__ = ["MAD_TO_SIGMA"]

MAD_TO_SIGMA = 1.482602218505602
"""σ of a normal distribution per median absolute deviation, 1 / Φ⁻¹(3/4)."""
