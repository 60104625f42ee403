"""Declared, validated node parameters from one specification file per node.

A specification (YAML, in the node's package, like moveit_servo's servo_parameters.yaml) maps each
parameter name to its ``type``, ``default``, ``unit``, ``description`` and ``validation`` rule. The
node declares them read-only (but those it changes itself, ``declare(writable=...)``) with that text
in the descriptor (``ros2 param describe`` shows it) and refuses an invalid value at start-up with a
``ParameterError`` naming the parameter, the value and the allowed range.

Types: double, int, bool, string, double_array, string_array. Validation rules (all optional; on
arrays they apply to every element): ``gt``, ``ge``, ``lt``, ``le`` (bounds; ``.inf`` allowed as a
value only where no upper bound is given), ``one_of`` (allowed values), ``size`` (allowed array
lengths), ``finite: false`` (allows inf; numbers must be finite otherwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from typing import Any

import yaml
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter

TYPES = {
    "double": Parameter.Type.DOUBLE,
    "int": Parameter.Type.INTEGER,
    "bool": Parameter.Type.BOOL,
    "string": Parameter.Type.STRING,
    "double_array": Parameter.Type.DOUBLE_ARRAY,
    "string_array": Parameter.Type.STRING_ARRAY,
}
RULES = ("gt", "ge", "lt", "le", "one_of", "size", "finite")


class ParameterError(ValueError):
    """A parameter value outside its rule; the message names the parameter and the allowed values."""


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    type: str
    default: Any
    unit: str
    description: str
    validation: dict

    def rule_text(self) -> str:
        v = self.validation
        parts = []
        for key, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            if key in v:
                parts.append(f"{sym} {v[key]:g}")
        if "one_of" in v:
            parts.append("one of " + ", ".join(map(str, v["one_of"])))
        if "size" in v:
            parts.append("length " + " or ".join(map(str, v["size"])))
        if self.type in ("double", "double_array") and v.get("finite", True):
            parts.append("finite")
        return ", ".join(parts) if parts else "any value"

    def descriptor(self, read_only: bool = True) -> ParameterDescriptor:
        unit = f" [{self.unit}]" if self.unit else ""
        return ParameterDescriptor(
            name=self.name,
            type=TYPES[self.type].value,
            description=f"{self.description}{unit}",
            additional_constraints=self.rule_text(),
            read_only=read_only,
        )

    def check(self, value: Any) -> Any:
        """The value, validated (ParameterError otherwise); arrays as tuples."""
        v = self.validation
        items = list(value) if self.type.endswith("_array") else [value]
        if "size" in v and len(items) not in v["size"]:
            self._fail(value)
        for item in items:
            if self.type.startswith("double"):
                if math.isnan(item) or (v.get("finite", True) and math.isinf(item)):
                    self._fail(value)
            if self.type.startswith(("double", "int")):
                if ("gt" in v and not item > v["gt"]) or ("ge" in v and not item >= v["ge"]):
                    self._fail(value)
                if ("lt" in v and not item < v["lt"]) or ("le" in v and not item <= v["le"]):
                    self._fail(value)
            if "one_of" in v and item not in v["one_of"]:
                self._fail(value)
        return tuple(items) if self.type.endswith("_array") else value

    def _fail(self, value: Any):
        unit = f" {self.unit}" if self.unit else ""
        raise ParameterError(f"parameter '{self.name}' = {value!r}{unit} is invalid: must be {self.rule_text()}")


def load_spec(package: str, resource: str) -> dict[str, ParameterSpec]:
    """The parameter specification ``resource`` (a YAML file inside python package ``package``)."""
    raw = yaml.safe_load(resources.files(package).joinpath(resource).read_text())
    specs = {}
    for name, entry in raw.items():
        kind = entry["type"]
        if kind not in TYPES:
            raise ValueError(f"{package}/{resource}: {name}: unknown type {kind!r}")
        validation = entry.get("validation") or {}
        unknown = set(validation) - set(RULES)
        if unknown:
            raise ValueError(f"{package}/{resource}: {name}: unknown rule(s) {sorted(unknown)}")
        default = entry.get("default")
        if kind == "double" and isinstance(default, int) and not isinstance(default, bool):
            default = float(default)
        if kind == "double_array" and default is not None:
            default = [float(x) for x in default]
        specs[name] = ParameterSpec(name, kind, default, str(entry.get("unit", "")), str(entry["description"]).strip(), validation)
    return specs


def declare(node, specs: dict[str, ParameterSpec], writable: tuple[str, ...] = ()) -> dict[str, Any]:
    """Declare every parameter of ``specs`` on ``node``; return their validated values.

    All are read-only but those named in ``writable``: values the node itself changes at run time (it
    refuses anyone else's change with an on-set-parameters callback of its own). A writable empty array
    is given its empty value, so that ``ros2 param get`` and ``dump`` show it (rclpy cannot infer the
    type of [], so an empty default is declared by type alone, "not set"). Raises ParameterError for a
    value of the wrong type or outside its rule."""
    values = {}
    for spec in specs.values():
        default = spec.default
        is_array = spec.type.endswith("_array")
        if default is None or (is_array and len(default) == 0):
            default = TYPES[spec.type]  # statically typed, no value: an empty array unless overridden
        read_only = spec.name not in writable
        try:
            param = node.declare_parameter(spec.name, default, spec.descriptor(read_only))
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raise ParameterError(f"parameter '{spec.name}': expected a {spec.type} ({spec.rule_text()}); {exc}") from None
        value = param.value
        if value is None:
            value = [] if is_array else None
            if is_array and not read_only:
                node.set_parameters([Parameter(spec.name, TYPES[spec.type], [])])
        if is_array:
            value = list(value)
        values[spec.name] = spec.check(value)
    return values


def describe(specs: dict[str, ParameterSpec]) -> str:
    """One line per parameter: name, type, default, unit, rule (for --help texts and the README)."""
    lines = []
    for s in specs.values():
        unit = f" [{s.unit}]" if s.unit else ""
        lines.append(f"{s.name} ({s.type}, default {s.default!r}){unit}: {s.description} ({s.rule_text()})")
    return "\n".join(lines)
