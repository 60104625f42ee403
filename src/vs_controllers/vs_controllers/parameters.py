"""The controllers' parameters (parameters.yaml) outside a node: defaults, overrides and their rules."""

from __future__ import annotations

from typing import Any, Mapping

from vs_graph.params import ParameterError, load_spec

SPECS = load_spec("vs_controllers", "parameters.yaml")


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
