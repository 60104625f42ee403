"""Episodes of a grid run through the batch engine of vs_core."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from vs_core import control, engine, gains, tasks
from vs_core.halt import HaltCriteria
from vs_core.noise import episode_seed
from vs_core.scene import Scene

from vs_orchestrator.config import Episode

COLUMNS = (
    "method", "task", "value", "noise_px", "depth_mode", "trial", "seed",
    *engine.METRICS, "halt_reason",
)


def run_episodes(
    episodes: list[Episode],
    base_seed: int,
    scene: Scene = Scene(),
    criteria: HaltCriteria = HaltCriteria(),
    interaction: str = "current",
    gains_path=None,
) -> list[dict]:
    """Result rows (``COLUMNS``) of ``episodes``, in their order. Episodes sharing a method and a
    depth mode run as one batch."""
    groups: dict[tuple[str, str], list[int]] = defaultdict(list)
    for i, ep in enumerate(episodes):
        groups[(ep.method, ep.depth_mode)].append(i)
    rows: list[dict | None] = [None] * len(episodes)
    goal = engine.scene_goal(scene)
    for (method, depth_mode), members in groups.items():
        law = control.make_law(method, goal, gains.load_gains(method, gains_path), interaction)
        eps = [episodes[i] for i in members]
        starts = np.empty((len(eps), 4, 4))
        for task in {ep.task for ep in eps}:
            sel = [j for j, ep in enumerate(eps) if ep.task == task]
            starts[sel] = tasks.start_pose(task, np.array([eps[j].value for j in sel]), scene)
        seeds = np.array(
            [episode_seed(base_seed, ep.method, ep.task, ep.value, ep.noise_px, ep.depth_mode, ep.trial) for ep in eps],
            dtype=np.uint64,
        )
        noise = np.array([ep.noise_px for ep in eps])
        results = engine.run(law, starts, seeds, noise, depth_mode, scene, criteria)
        for j, i in enumerate(members):
            ep = eps[j]
            rows[i] = {
                "method": ep.method, "task": ep.task, "value": ep.value, "noise_px": ep.noise_px,
                "depth_mode": ep.depth_mode, "trial": ep.trial, "seed": base_seed, **results.row(j),
            }
    return rows
