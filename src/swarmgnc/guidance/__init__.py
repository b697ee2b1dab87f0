"""Guidance: paths, the reference model, potential fields, coverage planning."""
