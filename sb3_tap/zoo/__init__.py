"""The sb3_tap zoo: YAML hyper-parameters, the ``sb3-tap`` command line (train, evaluate, sweep, plot, collect,
quickstart), result tables and plots, and the registration of the algorithms in rl_zoo3 (:func:`register_rl_zoo3`).

Imports point one way: the zoo imports the algorithms; the algorithms never import the zoo.
"""

from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.registry import ALGOS, get_algo_class, register_rl_zoo3

__all__ = ["ALGOS", "ZooError", "get_algo_class", "register_rl_zoo3"]
