"""What every algorithm of the package builds on: the offline algorithm base, its policies, minibatch sampling, the
one gradient-step helper, callbacks, network building blocks and the JSON model files.

The public names below are imported on first use (like the package root's): the zoo imports light modules of
``common`` (``settings``, ``files``) at start-up and should not pay for SB3's base class or torch with them. The
modules not listed (``settings``, ``files``, ``schedules``, ``model_files``' functions) are helpers of the package,
imported by their module path.
"""

from sb3_tap._lazy import lazy_exports

_MODULES = {
    "sb3_tap.common.offline_algorithm": ("OfflineAlgorithm", "TrainingDivergedError"),
    "sb3_tap.common.transition_algorithm": ("TransitionOfflineAlgorithm",),
    "sb3_tap.common.policies": ("OfflinePolicy",),
    "sb3_tap.common.sampling": ("ArraySampler",),
    "sb3_tap.common.updates": ("gradient_step",),
    "sb3_tap.common.callbacks": ("NormalizedScoreEvalCallback", "ResumableCheckpointCallback", "list_checkpoints"),
    "sb3_tap.common.model_files": ("ModelFileError", "UnsafeModelFileError"),
    "sb3_tap.common.mlp": ("DeterministicActor", "GaussianActor", "QNetworks", "ValueNetwork", "set_learning_rate"),
    "sb3_tap.common.transformer": ("CausalTransformer", "KVCache", "TransformerConfig", "configure_adamw"),
}
__getattr__, __dir__ = lazy_exports(__name__, {name: module for module, names in _MODULES.items() for name in names})

__all__ = [
    "ArraySampler",
    "CausalTransformer",
    "DeterministicActor",
    "GaussianActor",
    "KVCache",
    "ModelFileError",
    "NormalizedScoreEvalCallback",
    "OfflineAlgorithm",
    "OfflinePolicy",
    "QNetworks",
    "ResumableCheckpointCallback",
    "TrainingDivergedError",
    "TransformerConfig",
    "TransitionOfflineAlgorithm",
    "UnsafeModelFileError",
    "ValueNetwork",
    "configure_adamw",
    "gradient_step",
    "list_checkpoints",
    "set_learning_rate",
]
