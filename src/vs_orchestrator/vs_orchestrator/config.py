"""Sweep configuration: a YAML file validated into a grid of episodes.

Every error names the field, what it got and what is allowed (``ConfigError``).
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml

from vs_core.control import INTERACTIONS, LAWS
from vs_core.halt import HaltCriteria
from vs_core.scene import DEPTH_MODES, Scene
from vs_core.tasks import TASKS

ENGINES = ("batch", "graph")


class ConfigError(ValueError):
    """A configuration field that is missing, of the wrong type or out of range."""


@dataclass(frozen=True)
class Episode:
    """One episode of a grid: what identifies it (and so its noise stream)."""

    method: str
    task: str
    value: float
    noise_px: float
    depth_mode: str
    trial: int


@dataclass(frozen=True)
class SweepConfig:
    methods: tuple[str, ...]
    tasks: dict[str, tuple[float, ...]]
    noise_px: tuple[float, ...]
    depth_modes: tuple[str, ...]
    trials: int
    base_seed: int = 0
    interaction: str = "current"
    max_iterations: int = 300
    scene: Scene = field(default_factory=Scene)
    name: str = "sweep"

    @property
    def criteria(self) -> HaltCriteria:
        return HaltCriteria(max_iterations=self.max_iterations)

    def episodes(self) -> list[Episode]:
        """The grid in a fixed order; noise-free cells have one trial (they are deterministic)."""
        out = []
        for method, depth, (task, values) in itertools.product(self.methods, self.depth_modes, self.tasks.items()):
            for value, noise in itertools.product(values, self.noise_px):
                for trial in range(self.trials if noise > 0 else 1):
                    out.append(Episode(method, task, value, noise, depth, trial))
        return out

    def to_dict(self) -> dict:
        d = asdict(self)
        d["methods"] = list(self.methods)
        d["tasks"] = {k: list(v) for k, v in self.tasks.items()}
        d["noise_px"] = list(self.noise_px)
        d["depth_modes"] = list(self.depth_modes)
        return d


def _choice(field_name: str, value, allowed) -> str:
    if value is True and "true" in allowed:  # YAML reads a bare `true` as a boolean
        value = "true"
    if not isinstance(value, str) or value not in allowed:
        raise ConfigError(f"{field_name}: {value!r} is not allowed; allowed: {', '.join(allowed)}")
    return value


def _number(field_name: str, value, low=-np.inf, high=np.inf, integer=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{field_name}: expected a number, got {value!r}")
    if integer and int(value) != value:
        raise ConfigError(f"{field_name}: expected an integer, got {value!r}")
    if not (low <= value <= high) or not np.isfinite(value):
        raise ConfigError(f"{field_name}: {value!r} is outside [{low:g}, {high:g}]")
    return int(value) if integer else float(value)


def _list(field_name: str, value) -> list:
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{field_name}: expected a non-empty list, got {value!r}")
    return value


def _task_values(task: str, spec) -> tuple[float, ...]:
    t = TASKS[task]
    where = f"tasks.{task}"
    if spec == "default":
        return tuple(float(v) for v in t.default_values())
    if isinstance(spec, dict):
        unknown = set(spec) - {"start", "stop", "step"}
        if unknown or set(spec) != {"start", "stop", "step"}:
            raise ConfigError(f"{where}: a range needs exactly start, stop, step; got {sorted(spec)}")
        start, stop = (_number(f"{where}.{k}", spec[k], t.low, t.high) for k in ("start", "stop"))
        step = _number(f"{where}.step", spec["step"], 1e-9)
        n = int(np.floor((stop - start) / step + 1e-9)) + 1
        if n < 1:
            raise ConfigError(f"{where}: stop {stop:g} is below start {start:g}")
        return tuple(float(v) for v in np.round(start + step * np.arange(n), 10))
    values = _list(where, spec)
    return tuple(_number(f"{where}[{i}]", v, t.low, t.high) for i, v in enumerate(values))


def parse(raw) -> SweepConfig:
    """A validated SweepConfig from the YAML mapping ``raw``."""
    if not isinstance(raw, dict):
        raise ConfigError(f"config: expected a mapping at the top level, got {type(raw).__name__}")
    known = {"name", "methods", "tasks", "noise_px", "depth_modes", "trials", "base_seed", "interaction",
             "max_iterations", "scene"}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ConfigError(f"config: unknown field(s) {', '.join(unknown)}; allowed: {', '.join(sorted(known))}")
    for required in ("methods", "tasks", "noise_px", "depth_modes", "trials"):
        if required not in raw:
            raise ConfigError(f"{required}: missing (required fields: methods, tasks, noise_px, depth_modes, trials)")
    methods = tuple(_choice(f"methods[{i}]", m, tuple(LAWS)) for i, m in enumerate(_list("methods", raw["methods"])))
    if not isinstance(raw["tasks"], dict) or not raw["tasks"]:
        raise ConfigError(f"tasks: expected a mapping of task to values, got {raw['tasks']!r}")
    tasks = {_choice("tasks", t, tuple(TASKS)): _task_values(t, v) for t, v in raw["tasks"].items()}
    noise = tuple(_number(f"noise_px[{i}]", n, 0.0, 100.0) for i, n in enumerate(_list("noise_px", raw["noise_px"])))
    depths = tuple(_choice(f"depth_modes[{i}]", d, DEPTH_MODES) for i, d in enumerate(_list("depth_modes", raw["depth_modes"])))
    scene_raw = raw.get("scene", {}) or {}
    if not isinstance(scene_raw, dict) or set(scene_raw) - {"focal_px", "target_size_m", "goal_depth_m"}:
        raise ConfigError(f"scene: expected a mapping with focal_px, target_size_m, goal_depth_m; got {scene_raw!r}")
    scene = Scene(**{k: _number(f"scene.{k}", v, 1e-9) for k, v in scene_raw.items()})
    for name, values in (("methods", methods), ("noise_px", noise), ("depth_modes", depths)):
        if len(set(values)) != len(values):
            raise ConfigError(f"{name}: duplicate entries in {list(values)}")
    return SweepConfig(
        methods=methods,
        tasks=tasks,
        noise_px=noise,
        depth_modes=depths,
        trials=_number("trials", raw["trials"], 1, 1e6, integer=True),
        base_seed=_number("base_seed", raw.get("base_seed", 0), 0, 2**63 - 1, integer=True),
        interaction=_choice("interaction", raw.get("interaction", "current"), INTERACTIONS),
        max_iterations=_number("max_iterations", raw.get("max_iterations", 300), 1, 1e6, integer=True),
        scene=scene,
        name=str(raw.get("name", "sweep")),
    )


def load(path: Path | str) -> SweepConfig:
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from None
    try:
        return parse(raw)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
