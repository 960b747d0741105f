"""Simulator plugins (``SIMULATORS`` registry)."""
