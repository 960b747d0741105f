"""The framework core: interfaces, registries, the one rollout loop, metrics, artifacts, stages.

Core never imports a plugin by name; plugins arrive through the ``decovln.plugins`` entry points.
"""
