"""Q-learning over logged trials (seed eq. 4.1) and its ablations.

``qlearning`` is the one Q table; ``ablation`` replays logged sequences under other
alpha/gamma/reward constants, ``sweep`` and ``sweep_grammar`` build those grids,
``ablation_share`` and ``basin`` summarize them, ``q_history`` follows Q per trial.
"""
