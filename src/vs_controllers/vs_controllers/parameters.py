"""The controllers' parameters (parameters.yaml) outside a node: defaults, overrides and their rules."""

from __future__ import annotations

import math
from typing import Any, Mapping

from vs_core.gains import default_gains_path
from vs_graph.params import ParameterError, load_spec

SPECS = load_spec("vs_controllers", "parameters.yaml")

GOAL_PARAMETERS = ("goal_u", "goal_v", "goal_depth")
"""The goal in force: the node writes them when the goal changes (goal_features, ~/capture_goal)."""

SIMULATOR_PARAMETERS = {
    "mode": "episode",
    "start_enabled": True,
    "input_qos": "reliable",
    "camera_info_qos": "latched",
    "gains_file": str(default_gains_path()),
    "max_linear_accel": math.inf,
    "max_angular_accel": math.inf,
}
"""Where a controller in the simulator's episodes differs from the real-robot defaults of parameters.yaml
(the graph engine, the image loop and vs-bag replay of a simulator bag set them): episodes halt at
success, it servos from the start, reads the lockstep loop's reliable features and the simulator's
latched camera_info, runs the paper's calibrated gains (vs_core/data/gains.yaml) and changes its command
at once, as the batch engine does."""


def parameter_values(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Every parameter: ``overrides[name]`` or its default, checked against its rule (arrays as tuples,
    as a node declares them); ParameterError naming an unknown parameter or a value outside its rule."""
    unknown = sorted(set(overrides) - set(SPECS))
    if unknown:
        raise ParameterError(f"not a controller parameter: {', '.join(unknown)}; allowed: {', '.join(SPECS)}")
    values = {}
    for name, spec in SPECS.items():
        if name in overrides:
            value = overrides[name]
        else:
            value = [] if spec.default is None and spec.type.endswith("_array") else spec.default
        values[name] = spec.check(value)
    return values
