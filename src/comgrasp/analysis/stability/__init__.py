"""Stability measurement (seed section 4.3): clouds + TF -> dtheta, dz, Theta, Z and flags.

``measure`` is the pure measurement, ``clouds`` and ``knn`` its point-cloud steps,
``replay`` re-measures recorded sessions under other parameters (its keywords, defined once,
in ``replay_options``), ``measure_cache`` keeps those measurements across a sweep.
"""
