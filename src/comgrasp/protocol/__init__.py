"""The thesis's online episode protocol, run against any :class:`~comgrasp.protocol.cell.Cell`.

``cell`` says what a robot cell must do (move, grip, lift, look, TF); ``episode`` is the loop
(perception, candidate planning, epsilon-greedy choice, grasp, lift, measure, reward, Q update,
validation of a*) that records a session through :class:`comgrasp.recorder.SessionRecorder`.
"""
