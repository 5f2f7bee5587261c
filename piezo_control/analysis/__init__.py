"""Analysis of one design: the conditions and bounds of Theorems 1-3, robustness to model error,
linear and describing-function analysis, tracking and event metrics, and standard plots.
"""
