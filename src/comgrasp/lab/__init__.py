"""The real cell: a UFactory xArm6 through its Python SDK and two RealSense cameras.

``record --cell xarm`` runs the thesis's episode protocol (:mod:`comgrasp.protocol.episode`)
against :class:`comgrasp.lab.xarm_cell.XArmCell`; safety lives at the SDK boundary
(:mod:`comgrasp.lab.xarm_driver`), depth becomes clouds in one function
(:mod:`comgrasp.lab.depth_cloud`) shared with ``import realsense``.
"""
