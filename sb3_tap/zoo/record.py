"""``sb3-tap record``: an mp4 of a run's model acting, rendered headless; with ``--plan``, the planner's predicted
return drawn beside the frames against what the episode then collected.

The model file alone is enough (it rebuilds its env: no dataset needed). The episodes follow ``sb3-tap evaluate``'s
convention (the final model, env seeds from 0, deterministic actions). The video goes to
``RUN_DIR/video_<model>_seed<S>_<N>ep[_plan].mp4`` unless ``--output`` says otherwise, and replaces an existing file
only with ``--overwrite``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.evaluate import DEFAULT_MODEL, DEFAULT_SEED, load_run_model
from sb3_tap.zoo.runs import RunDir


def record(
    path: str,
    episodes: int = 1,
    output: str | None = None,
    plan: bool = False,
    which: str = DEFAULT_MODEL,
    seed: int = DEFAULT_SEED,
    width: int = 480,
    height: int = 480,
    fps: int = 30,
    camera: str | None = "auto",
    device: str = "auto",
    threads: int = 1,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Record ``episodes`` episodes of a run's model into one mp4; returns what was written.

    :param path: run directory
    :param episodes: episodes, one after the other in the video
    :param output: the video file (default: ``RUN_DIR/video_<model>_seed<S>_<N>ep[_plan].mp4``)
    :param plan: draw the plans' predicted return beside the frames (planners only: TAP)
    :param which: ``"final"``, ``"best"`` or ``"auto"`` (as ``sb3-tap evaluate``)
    :param seed: seed of the first episode's reset (episode i: ``seed + i``)
    :param width: frame width in pixels (even: H.264 needs even sizes)
    :param height: frame height in pixels (even)
    :param fps: frames per second
    :param camera: MuJoCo camera name; ``"auto"``: the body-tracking camera ``track`` where the env has one
        (Gymnasium's locomotion envs), else the env's default view
    :param device: torch device
    :param threads: torch intra-op threads (0: torch's default)
    :param overwrite: replace an existing video
    :return: ``{"video": path, "frames": n, "size": [height, width], "episodes": [{"return", "length"}, ...]}``
    :raises ZooError: for bad input, a model that cannot plan with ``--plan``, or no headless GL backend
    """
    import numpy as np
    import torch

    from sb3_tap.common.video import (
        RenderError,
        make_rendering_env,
        plan_panel,
        realised_returns,
        record_episode,
        write_mp4,
    )

    if episodes < 1 or fps < 1:
        raise ZooError(f"--episodes and --fps must be >= 1, got {episodes} and {fps}")
    if width < 16 or height < 16 or width % 2 or height % 2:
        raise ZooError(f"--width and --height must be even numbers >= 16 (H.264), got {width} x {height}")
    if threads > 0:
        torch.set_num_threads(threads)
    run = RunDir(Path(path)).require_run()
    model, _, label = load_run_model(run, which, device)
    if plan and not hasattr(model.policy, "last_plan"):
        raise ZooError(f"--plan draws a planner's predicted returns: expected a TAP run, got {type(model).__name__}")
    video = Path(output) if output else run.path / f"video_{label}_seed{seed}_{episodes}ep{'_plan' if plan else ''}.mp4"
    if video.suffix.lower() != ".mp4":
        raise ZooError(f"--output must be an .mp4 file, got {video}")
    if video.exists() and not overwrite:
        raise ZooError(f"{video} exists; expected a new file: pass --overwrite to replace it, or --output FILE.mp4")
    summary: list[dict[str, float]] = []
    try:
        env = make_rendering_env(model.make_eval_env, camera, width=width, height=height)
    except (ValueError, TypeError) as error:  # an old model file without its dataset; an env without these kwargs
        raise ZooError(f"cannot make a rendering env: {error}") from error

    def frames() -> Iterator[np.ndarray]:
        # one episode's frames in memory at a time: the panel needs the whole episode (what it collected later on)
        for index in range(episodes):
            episode = record_episode(model, env, seed=seed + index)
            summary.append({"return": episode.episode_return, "length": len(episode.rewards)})
            if plan:
                realised = realised_returns(episode, float(model.discount), getattr(model, "termination_penalty", None))
                yield from plan_panel(episode, realised, height=height, width=width)
            else:
                yield from episode.frames

    try:
        count, shape = write_mp4(video, frames(), fps=fps)
    except RenderError as error:
        raise ZooError(str(error)) from error
    finally:
        env.close()
    return {"video": str(video), "frames": count, "size": list(shape[:2]), "episodes": summary}
