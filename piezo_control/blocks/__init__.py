"""The piezo stage as python-control blocks (continuous and sampled) and its small-signal (branch)
linearisation.
"""
