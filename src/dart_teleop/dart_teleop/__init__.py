"""Supervisor input, noise injection and recording for DART."""
