"""Trajectory Transformer baseline (Janner et al., 2021): per-dimension tokens, GPT, beam-search planning."""

from sb3_tap.baselines.tt.latency import random_tt_policy, time_tt_decisions
from sb3_tap.baselines.tt.model import Discretizer, TrajectoryGPT
from sb3_tap.baselines.tt.planning import BeamPlan, BeamSearchConfig, beam_plan
from sb3_tap.baselines.tt.tt import TT, TTPolicy

__all__ = [
    "TT",
    "BeamPlan",
    "BeamSearchConfig",
    "Discretizer",
    "TTPolicy",
    "TrajectoryGPT",
    "beam_plan",
    "random_tt_policy",
    "time_tt_decisions",
]
