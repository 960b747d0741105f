"""Correction strategies: ``trust_region`` (paper Algorithm 1) and ``dagger`` (VLN-CE's trainer)."""
