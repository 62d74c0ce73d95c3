"""Offline RL baselines in the package's API: behaviour cloning, IQL, CQL and TD3+BC."""

from sb3_tap.baselines.bc import BC, BCPolicy
from sb3_tap.baselines.cql import CQL, CQLPolicy
from sb3_tap.baselines.iql import IQL, IQLPolicy
from sb3_tap.baselines.td3bc import TD3BC, TD3BCPolicy

__all__ = ["BC", "CQL", "IQL", "TD3BC", "BCPolicy", "CQLPolicy", "IQLPolicy", "TD3BCPolicy"]
