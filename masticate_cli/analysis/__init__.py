"""Jaw-motion analysis: ranges of motion, chewing cycles, helical axes, the noise floor."""
