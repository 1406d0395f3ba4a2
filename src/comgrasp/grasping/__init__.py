"""Grasp candidate generation (major-axis, grid), validation and Q-table state keys.

Shared by the twin (online) and the analysis (offline, imported logs).
"""
