"""Ray for the zoo: connecting (or starting a local instance), whether every node sees a folder, whether runs fit.

Everything here imports Ray lazily (:func:`sb3_tap.zoo.extras.require`), so the zoo works without the ``ray`` extra.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.extras import require

#: Ray's resource names of the ``resources:`` keys
RAY_RESOURCE_NAMES = {"num_cpus": "CPU", "num_gpus": "GPU", "memory": "memory"}


def connect(address: str | None = None) -> bool:
    """Connect to a Ray cluster, or start a local Ray instance; returns whether this call did (then call ``shutdown``).

    An already initialised Ray (``ray.init(...)`` in the same process) is used as it is.

    :param address: ``None`` (a new local instance with this machine's CPUs), ``auto`` (the cluster this machine is part
        of: ``ray start``), ``HOST:PORT`` or ``ray://HOST:PORT`` (Ray client; needs ``pip install "ray[client]"``)
    :raises ZooError: when Ray is not installed or the cluster cannot be reached
    """
    ray = require("ray")
    if ray.is_initialized():
        return False
    try:
        if address is None:
            ray.init(include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    except Exception as error:  # ConnectionError, a missing ray[client], a bad address, ...
        where = "start a local Ray instance" if address is None else f"connect to the Ray cluster at {address!r}"
        raise ZooError(f"cannot {where}: {type(error).__name__}: {' '.join(str(error).split())}") from error
    return True


def shutdown() -> None:
    """Disconnect from Ray (stopping the local instance :func:`connect` started)."""
    require("ray").shutdown()


def _path_exists(path: str) -> tuple[str, bool]:
    """On a worker: (node address, whether ``path`` exists there)."""
    import ray

    return ray.util.get_node_ip_address(), os.path.exists(path)


def nodes_not_seeing(path: str | Path, timeout_s: float = 300.0) -> list[str]:
    """Addresses of the alive Ray nodes on which ``path`` (a file the driver just wrote) does not exist.

    One zero-CPU task pinned to each node looks for the file: an empty list means every node shares the driver's view
    of that folder (a shared filesystem mounted at the same path, or a single-machine cluster).

    :param path: an absolute path of a file written by the driver
    :param timeout_s: how long to wait for the probes (a node that does not answer in time counts as not seeing it)
    """
    ray = require("ray")
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    probe = ray.remote(num_cpus=0, max_retries=1)(_path_exists)
    nodes = [node for node in ray.nodes() if node.get("Alive")]
    refs = [
        probe.options(scheduling_strategy=NodeAffinitySchedulingStrategy(node["NodeID"], soft=False)).remote(str(path))
        for node in nodes
    ]
    ready, _ = ray.wait(refs, num_returns=len(refs), timeout=timeout_s)
    missing = []
    for node, ref in zip(nodes, refs, strict=True):
        seen = ray.get(ref)[1] if ref in ready else False
        if not seen:
            missing.append(str(node.get("NodeManagerAddress", node["NodeID"])))
    return missing


def unfit_requests(requests: dict[str, dict[str, Any]]) -> list[str]:
    """The requests no alive node of the cluster can hold (a task must fit on one node), described in one line each.

    :param requests: ``{title: {num_cpus, num_gpus, memory}}``
    """
    ray = require("ray")
    nodes = [node.get("Resources", {}) for node in ray.nodes() if node.get("Alive")]
    problems = []
    for title, request in requests.items():
        wanted = {RAY_RESOURCE_NAMES[key]: float(value) for key, value in request.items() if value}
        if any(all(node.get(name, 0.0) >= amount for name, amount in wanted.items()) for node in nodes):
            continue
        largest = {name: max((node.get(name, 0.0) for node in nodes), default=0.0) for name in wanted}
        shown = ", ".join(f"{name} {amount:g} (largest node: {largest[name]:g})" for name, amount in wanted.items())
        problems.append(f"{title} asks for {shown}")
    return problems
