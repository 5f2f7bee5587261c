"""Studies over many runs: Monte Carlo over mismatched stages, the comparison with the baselines,
and robust tuning of an ETSMC design for a specification.
"""
