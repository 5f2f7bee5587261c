"""The plant model: validated parameter sets, the Bouc-Wen hysteresis element (2), the closed-form
mechanics of (1), reference trajectories and parameter uncertainty. Pure numerics: the
python-control blocks are in :mod:`piezo_control.blocks`.
"""
