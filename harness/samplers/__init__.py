"""Sampling routines as a family: χ² goodness of fit of a sampler against the density it
claims, and the checks a renderer's sampler owes beside it (THEORY §13)."""
