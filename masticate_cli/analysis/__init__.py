"""Jaw-motion analysis: what jaw researchers record motion for.

ROM, cycles, helical axes, noise.
"""
