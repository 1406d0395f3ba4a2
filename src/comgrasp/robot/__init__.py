"""The xArm6 cell's robot: kinematics and TF tree of the arm, geometry of the parallel gripper.

Shared by the twin (physics, cameras) and the grasp validation (reach, IK, collisions), so a real
arm driver and the analysis see the same robot the twin simulates.
"""
