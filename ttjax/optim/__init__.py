"""Numerical optimisation: the batched, jittable constrained solver (augmented Lagrangian with a projected
trust-region Newton step) and small linear-algebra helpers. Knows nothing about table tennis.
"""
