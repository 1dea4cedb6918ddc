"""Tolerances and fixed numbers, in one place (machine and material numbers live in profiles)."""

#: Relative tolerance for geometric comparisons (scaled by the cloud's extent).
GEOM_RTOL = 1e-9
