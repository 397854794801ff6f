"""LMI-based H-infinity synthesis and analysis."""
