"""Sensing on a real stage: a noisy, quantised position measurement and the velocity estimators that
turn it into the state a controller needs.
"""
