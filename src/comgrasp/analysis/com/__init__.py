"""Centre-of-mass estimation from grasp outcomes: ``estimate`` (the entry point), the
major-axis (``axis``) and grid (``grid``) estimators, and the tilt model they share
(``model``)."""
