"""Jaw-motion analysis: ROM, cycles, helical axes, noise.

What jaw researchers record motion for.
"""
