"""The sb3_tap zoo: YAML hyper-parameters, the ``sb3-tap`` command line (train, evaluate, sweep, plot, collect,
quickstart, record), result tables and plots, a profile's constructor arguments for Python use
(:func:`profile_kwargs`), and the registration of the algorithms in rl_zoo3 (:func:`register_rl_zoo3`).

Imports point one way: the zoo imports the algorithms; the algorithms never import the zoo.
"""

from sb3_tap.zoo.config import profile_kwargs
from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.registry import ALGOS, get_algo_class, register_rl_zoo3

__all__ = ["ALGOS", "ZooError", "get_algo_class", "profile_kwargs", "register_rl_zoo3"]
