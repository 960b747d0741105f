"""The framework core, what plugins import: interfaces, registries, actions, types, geometry, the one
rollout loop, metrics and a verdict's statistics, plus the small helpers plugins share (atomic
writes, episode files, the depth target, input edits).

Core never imports a plugin by name (plugins arrive through the ``decovln.plugins`` entry points),
nor ``decovln.pipeline`` or ``decovln.serve``.
"""
