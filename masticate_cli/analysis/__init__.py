"""Jaw-motion analysis: what jaw motion is recorded for (ROM, cycles, helical axes, noise)."""
