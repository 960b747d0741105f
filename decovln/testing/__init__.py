"""Contract tests every plugin must pass, for built-in and third-party plugins alike.

``check_config`` checks one ``conf/<group>/<option>.yaml`` against its plugin (registered name,
accepted keys, yaml defaults equal to constructor defaults); ``check_behaviour`` runs the family's
behaviour contract on the plugin built from that yaml at ``scale=smoke``. ``yaml_options`` lists
the options of a config folder. CONTRIBUTING.md shows a plugin package running them on itself.
"""

from decovln.testing.behaviour import (
    check_behaviour,
    check_correction,
    check_memory,
    check_policy,
    check_simulator,
)
from decovln.testing.configs import ContractError, check_config, compose_plugin, yaml_options

__all__ = [
    "ContractError",
    "check_behaviour",
    "check_config",
    "check_correction",
    "check_memory",
    "check_policy",
    "check_simulator",
    "compose_plugin",
    "yaml_options",
]
