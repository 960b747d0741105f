"""The Hydra configs (``config.yaml`` and one folder per group), loaded as ``pkg://decovln.conf``."""
