"""Scene perception: segmentation, features, registration and verification of the object.

``fit`` is the pure pipeline, ``params`` its settings, ``scene`` runs it on one recorded
scene, ``replay`` over recorded sessions.
"""
