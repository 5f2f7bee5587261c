"""Reproduction of the paper's Section IV (step and sinusoid), and the paper's design on a real
stage.
"""
