"""Sweep configuration: a YAML file validated into a grid of episodes.

Every error names the field, what it got and what is allowed (``ConfigError``).
"""

from __future__ import annotations

import dataclasses
import itertools
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml

from vs_core import gains as core_gains
from vs_core.control import DOFS, INTERACTIONS, LAWS
from vs_core.halt import HaltCriteria
from vs_core.scene import DEPTH_MODES, Scene
from vs_core.tasks import TASKS

ENGINES = ("batch", "graph")
PAPER_METHODS = ("ibvs", "2.5d", "kd", "pcsh")
ABLATION_FIELDS = ("interaction", "scene", "gains", "trials")
GAIN_LIMIT = 2.0
"""The largest gain per iteration accepted: above 2 even a perfectly modelled error, (1 - g) e, grows
at every step."""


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
class Ablation:
    """A variant of a sweep, run by the sweep after its grid on the cells of the claims that do not reproduce:
    the fields that are not None replace the sweep's (``scene`` is the whole scene, overrides applied;
    ``gains`` a setting of ``parse_gains``, or "uniform": each method one gain on all six DOFs, the
    median of the sweep's six)."""

    name: str
    interaction: str | None = None
    scene: Scene | None = None
    gains: float | tuple[float, ...] | str | None = None
    trials: int | None = None

    def describe(self, base: Scene) -> str:
        """In words, e.g. ``interaction matrix at the goal; 20 trials per noisy cell``."""
        trials = f"{self.trials} trials per noisy cell" if self.trials is not None else ""
        return "; ".join(p for p in (self.change(base), trials) if p) or "no change"

    def change(self, base: Scene) -> str:
        """The modelling choice it changes, e.g. ``target 0.3 m (167 px wide at the goal)``."""
        parts = []
        if self.interaction is not None:
            where = {"current": "the current features", "goal": "the goal", "mean": "the mean of current and goal"}
            parts.append(f"interaction matrix at {where[self.interaction]}")
        if self.scene is not None:
            s = self.scene
            if s.target_size_m != base.target_size_m:
                parts.append(f"target {s.target_size_m:g} m ({s.focal_px * s.target_size_m / s.goal_depth_m:.0f} px "
                             "wide at the goal)")
            if s.focal_px != base.focal_px:
                parts.append(f"focal length {s.focal_px:g} px")
            if s.goal_depth_m != base.goal_depth_m:
                parts.append(f"goal depth {s.goal_depth_m:g} m")
        if self.gains == "uniform":
            parts.append("uniform gains (one per method, the median of its six calibrated gains)")
        elif self.gains is not None:
            parts.append(describe_gains(self.gains))
        return "; ".join(parts)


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
    ablations: tuple[Ablation, ...] = ()
    gains: float | tuple[float, ...] | str | None = None  # parse_gains; None: the calibrated gains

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
        """The config as the YAML mapping that ``parse`` reads back to an equal config."""
        d = asdict(self)
        d["methods"] = list(self.methods)
        d["tasks"] = {k: list(v) for k, v in self.tasks.items()}
        d["noise_px"] = list(self.noise_px)
        d["depth_modes"] = list(self.depth_modes)
        d["ablations"] = {a["name"]: {k: _plain(v) for k, v in a.items() if k != "name" and v is not None}
                          for a in d["ablations"]}
        if not self.ablations:
            del d["ablations"]
        if self.gains is None:
            del d["gains"]
        else:
            d["gains"] = _plain(self.gains)
        return d

    def ablation(self, name: str) -> "SweepConfig":
        """The sweep's variant ``name`` (one of ``ablations``), itself without ablations."""
        for a in self.ablations:
            if a.name == name:
                return dataclasses.replace(
                    self, name=f"{self.name}/{a.name}", ablations=(),
                    interaction=a.interaction if a.interaction is not None else self.interaction,
                    scene=a.scene if a.scene is not None else self.scene,
                    trials=a.trials if a.trials is not None else self.trials,
                    gains=a.gains if a.gains is not None else self.gains)
        raise ValueError(f"no ablation {name!r}; the config has {', '.join(a.name for a in self.ablations) or 'none'}")


def _choice(field_name: str, value, allowed) -> str:
    if value is True and "true" in allowed:  # YAML reads a bare `true` as a boolean
        value = "true"
    if not isinstance(value, str) or value not in allowed:
        raise ConfigError(f"{field_name}: {value!r} is not allowed; allowed: {', '.join(allowed)}")
    return value


def _method(field_name: str, value) -> str:
    if isinstance(value, str) and value in PAPER_METHODS and value not in LAWS:
        raise ConfigError(f"{field_name}: {value!r} is a method of the paper but has no control law in this "
                          f"build (vs_core.control.LAWS has {', '.join(LAWS)})")
    return _choice(field_name, value, tuple(LAWS))


def _scene(field_name: str, raw, base: Scene) -> Scene:
    allowed = ("focal_px", "target_size_m", "goal_depth_m")
    if not isinstance(raw, dict) or set(raw) - set(allowed):
        raise ConfigError(f"{field_name}: expected a mapping with {', '.join(allowed)}; got {raw!r}")
    return dataclasses.replace(base, **{k: _number(f"{field_name}.{k}", v, 1e-9) for k, v in raw.items()})


def _ablations(raw, base: Scene, base_dir: Path, methods: tuple[str, ...]) -> tuple[Ablation, ...]:
    if not isinstance(raw, dict):
        raise ConfigError(f"ablations: expected a mapping of name to overrides, got {raw!r}")
    out = []
    for name, spec in raw.items():
        where = f"ablations.{name}"
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            raise ConfigError(f"ablations: name {name!r} must be letters, digits, '_', '.' or '-' (a directory name)")
        if not isinstance(spec, dict) or not spec or set(spec) - set(ABLATION_FIELDS):
            raise ConfigError(f"{where}: expected a non-empty mapping of {', '.join(ABLATION_FIELDS)}; got {spec!r}")
        out.append(Ablation(
            name,
            interaction=(_choice(f"{where}.interaction", spec["interaction"], INTERACTIONS)
                         if "interaction" in spec else None),
            scene=_scene(f"{where}.scene", spec["scene"], base) if "scene" in spec else None,
            gains=(parse_gains(f"{where}.gains", spec["gains"], base_dir, methods, allow_uniform=True)
                   if "gains" in spec else None),
            trials=_number(f"{where}.trials", spec["trials"], 1, 1e6, integer=True) if "trials" in spec else None,
        ))
    return tuple(out)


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


def parse(raw, base_dir: Path | str = ".") -> SweepConfig:
    """A validated SweepConfig from the YAML mapping ``raw``; a gains file is relative to ``base_dir``."""
    if not isinstance(raw, dict):
        raise ConfigError(f"config: expected a mapping at the top level, got {type(raw).__name__}")
    known = {"name", "methods", "tasks", "noise_px", "depth_modes", "trials", "base_seed", "interaction",
             "max_iterations", "scene", "ablations", "gains"}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ConfigError(f"config: unknown field(s) {', '.join(unknown)}; allowed: {', '.join(sorted(known))}")
    for required in ("methods", "tasks", "noise_px", "depth_modes", "trials"):
        if required not in raw:
            raise ConfigError(f"{required}: missing (required fields: methods, tasks, noise_px, depth_modes, trials)")
    methods = tuple(_method(f"methods[{i}]", m) for i, m in enumerate(_list("methods", raw["methods"])))
    if not isinstance(raw["tasks"], dict) or not raw["tasks"]:
        raise ConfigError(f"tasks: expected a mapping of task to values, got {raw['tasks']!r}")
    tasks = {_choice("tasks", t, tuple(TASKS)): _task_values(t, v) for t, v in raw["tasks"].items()}
    noise = tuple(_number(f"noise_px[{i}]", n, 0.0, 100.0) for i, n in enumerate(_list("noise_px", raw["noise_px"])))
    depths = tuple(_choice(f"depth_modes[{i}]", d, DEPTH_MODES) for i, d in enumerate(_list("depth_modes", raw["depth_modes"])))
    scene = _scene("scene", raw.get("scene", {}) or {}, Scene())
    ablations = _ablations(raw.get("ablations", {}) or {}, scene, Path(base_dir), methods)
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
        ablations=ablations,
        gains=parse_gains("gains", raw["gains"], Path(base_dir), methods) if raw.get("gains") is not None else None,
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
        return parse(raw, path.parent)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


# --- gains: the config's `gains:` and an ablation's, `vs-orchestrate episode --gains` ---------------


def parse_gains(field_name: str, raw, base_dir: Path | str = ".", methods=(), allow_uniform: bool = False):
    """A gains setting: one number (every DOF of every method, as ViSP's and the Machine Vision Toolbox's
    lambda), six numbers (Tx, Ty, Tz, wx, wy, wz, for every method), or the path of a gains file
    (vs_core/data/gains.yaml's layout, relative to ``base_dir``) with a row for every one of ``methods``;
    "uniform" too where ``allow_uniform``. Every gain in [0, GAIN_LIMIT] per iteration, not all zero.
    Returns a float, a tuple of six floats, "uniform" or the file's absolute path."""
    allowed = ("a number, six numbers (" + ", ".join(DOFS) + ")"
               + (", a gains file or 'uniform'" if allow_uniform else " or a gains file"))
    if isinstance(raw, str):
        if raw == "uniform" and allow_uniform:
            return raw
        path = (Path(base_dir) / raw).resolve()
        if not path.is_file():
            raise ConfigError(f"{field_name}: {raw!r} is no file ({path}); expected {allowed}")
        for method in methods:
            try:
                _check_gain_values(field_name, core_gains.load_gains(method, path), f"{path} ({method})")
            except (OSError, ValueError, yaml.YAMLError, AttributeError, TypeError) as exc:
                if isinstance(exc, ConfigError):
                    raise
                raise ConfigError(f"{field_name}: {path} is not a gains file with every method's six gains: {exc}") \
                    from None
        return str(path)
    if isinstance(raw, list):
        if len(raw) != len(DOFS):
            raise ConfigError(f"{field_name}: {len(raw)} values {raw!r}; expected {allowed}")
        values = tuple(_number(f"{field_name}[{i}]", v) for i, v in enumerate(raw))
        _check_gain_values(field_name, values, "")
        return values
    value = _number(field_name, raw)
    if value == 0:
        raise ConfigError(f"{field_name}: 0 on every DOF never moves the camera; expected a gain in (0, {GAIN_LIMIT:g}]")
    _check_gain_values(field_name, (value,), "")
    return value


def _check_gain_values(field_name: str, values, where: str) -> None:
    source = f" in {where}" if where else ""
    names = [f"gain {dof} = " for dof in DOFS] if len(values) == len(DOFS) else [""]
    for name, g in zip(names, values):
        if not (np.isfinite(g) and 0.0 <= g <= GAIN_LIMIT):
            raise ConfigError(f"{field_name}: {name}{float(g)!r}{source} is outside [0, {GAIN_LIMIT:g}] per iteration "
                              f"(above {GAIN_LIMIT:g} even a perfectly modelled error grows at every step)")
    if not any(values):
        raise ConfigError(f"{field_name}: every gain is 0{source}: the camera would never move")


def gains_table(setting, methods, base_path: Path | str | None = None) -> dict[str, dict[str, float]]:
    """{method: {dof: gain}} of a ``parse_gains`` setting for ``methods``; "uniform" and a file read
    ``base_path`` (default: the calibrated gains file) and the file."""
    if isinstance(setting, str):
        source = base_path if setting == "uniform" else setting
        rows = {m: core_gains.load_gains(m, source) for m in methods}
        if setting == "uniform":
            rows = {m: np.full(len(DOFS), np.median(g)) for m, g in rows.items()}
    else:
        values = np.broadcast_to(np.asarray(setting, dtype=float), (len(DOFS),))
        rows = {m: values for m in methods}
    return {m: {dof: float(g) for dof, g in zip(DOFS, row)} for m, row in rows.items()}


def describe_gains(setting) -> str:
    """A gains setting in words, e.g. ``gains 0.1 on every DOF``."""
    if isinstance(setting, str):
        return "uniform gains" if setting == "uniform" else f"gains from {Path(setting).name}"
    if isinstance(setting, (tuple, list)):
        return "gains (" + ", ".join(DOFS) + ") = (" + ", ".join(f"{g:g}" for g in setting) + ") for every method"
    return f"one gain {setting:g} on every DOF of every method"


def _plain(value):
    """A config value as YAML writes it (tuples as lists)."""
    return list(value) if isinstance(value, tuple) else value
