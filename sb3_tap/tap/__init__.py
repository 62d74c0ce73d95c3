"""The Trajectory Autoencoding Planner."""

from sb3_tap.tap.planning import LatentPlanner, Plan, PlannerConfig
from sb3_tap.tap.policies import TAPPolicy
from sb3_tap.tap.tap import TAP

__all__ = ["TAP", "LatentPlanner", "Plan", "PlannerConfig", "TAPPolicy"]
