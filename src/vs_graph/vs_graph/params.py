"""Declared, validated node parameters from one specification file per node.

A specification (YAML, in the node's package, like moveit_servo's servo_parameters.yaml) maps each
parameter name to its ``type``, ``default``, ``unit``, ``description`` and ``validation`` rule. The
node declares them read-only (but those it changes itself, ``declare(writable=...)``) with that text
in the descriptor (``ros2 param describe`` shows it) and refuses an invalid value at start-up with a
``ParameterError`` naming the parameter, the value and the allowed range.

Types: double, int, bool, string, double_array, string_array. Validation rules (all optional; on
arrays they apply to every element): ``gt``, ``ge``, ``lt``, ``le`` (bounds; ``.inf`` allowed as a
value only where no upper bound is given), ``one_of`` (allowed values), ``size`` (allowed array
lengths), ``finite: false`` (allows inf; numbers must be finite otherwise). Every numeric parameter
has a lower and an upper bound (or ``finite: false``) and a unit (tests/test_parameter_properties.py).

Only ``declare`` and ``ParameterSpec.descriptor`` need ROS (imported there): the specifications and
``check`` are usable without rclpy (the unit tests, ``vs-bag replay``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from importlib import resources
from typing import Any

import yaml

_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
"""libyaml's safe loader where PyYAML has it (a tenth of the pure-Python one's time)."""

TYPES = {
    "double": "DOUBLE",
    "int": "INTEGER",
    "bool": "BOOL",
    "string": "STRING",
    "double_array": "DOUBLE_ARRAY",
    "string_array": "STRING_ARRAY",
}
"""Spec type -> the name of its rclpy Parameter.Type."""
_PYTHON_TYPES = {"double": (float, int), "int": (int,), "bool": (bool,), "string": (str,)}
"""Element type -> the Python types a value of it may have (an int is a double too; a bool is neither)."""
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
                parts.append(f"{sym} {_number(v[key])}")
        if "one_of" in v:
            parts.append("one of " + ", ".join(map(str, v["one_of"])))
        if "size" in v:
            parts.append("length " + " or ".join(map(str, v["size"])))
        if self.type in ("double", "double_array"):
            parts.append("finite" if v.get("finite", True) else "inf allowed")
        return ", ".join(parts) if parts else "any value"

    def descriptor(self, read_only: bool = True):
        """rcl_interfaces/ParameterDescriptor with the description, unit and rule; read-only unless asked."""
        from rcl_interfaces.msg import ParameterDescriptor

        unit = f" [{self.unit}]" if self.unit else ""
        return ParameterDescriptor(
            name=self.name,
            type=_ros_type(self.type).value,
            description=f"{self.description}{unit}",
            additional_constraints=self.rule_text(),
            read_only=read_only,
        )

    def check(self, value: Any) -> Any:
        """The value, validated (ParameterError otherwise); arrays as tuples, doubles as floats."""
        v = self.validation
        array = self.type.endswith("_array")
        if array and not isinstance(value, (list, tuple)):
            self._fail(value, wrong_type=True)
        items = list(value) if array else [value]
        if "size" in v and len(items) not in v["size"]:
            self._fail(value)
        element = self.type.removesuffix("_array")
        checked = []
        for item in items:
            if not isinstance(item, _PYTHON_TYPES[element]) or (element != "bool" and isinstance(item, bool)):
                self._fail(value, wrong_type=True)
            if element == "double":
                try:
                    item = float(item)
                except OverflowError:  # an int beyond any double
                    self._fail(value)
                if math.isnan(item) or (v.get("finite", True) and math.isinf(item)):
                    self._fail(value)
            if element in ("double", "int"):
                if ("gt" in v and not item > v["gt"]) or ("ge" in v and not item >= v["ge"]):
                    self._fail(value)
                if ("lt" in v and not item < v["lt"]) or ("le" in v and not item <= v["le"]):
                    self._fail(value)
            if "one_of" in v and item not in v["one_of"]:
                self._fail(value)
            checked.append(item)
        return tuple(checked) if array else checked[0]

    def _fail(self, value: Any, wrong_type: bool = False):
        if wrong_type:
            raise ParameterError(f"parameter '{self.name}' = {_shown(value)} (of type {type(value).__name__}) is "
                                 f"invalid: {self.expected()}")
        unit = f" {self.unit}" if self.unit else ""
        raise ParameterError(f"parameter '{self.name}' = {_shown(value)}{unit} is invalid: must be {self.rule_text()}")

    def expected(self) -> str:
        return f"expected a {self.type} ({self.rule_text()})"


def _number(x) -> str:
    """A bound as written: an int in full, a float in the shortest form (1e+06, 0.25, inf)."""
    return str(x) if isinstance(x, int) else f"{x:g}"


def _shown(value: Any) -> str:
    return _cut(repr(value))


def _cut(text: str, limit: int = 80) -> str:
    """``text`` on one line, cut to ``limit`` characters."""
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


_GIVEN = re.compile(r"to '(.*)' of type '(\w+)'", re.DOTALL)
"""The value and type an override had, in rclpy's InvalidParameterTypeException text."""


def _ros_type(kind: str):
    from rclpy.parameter import Parameter

    return getattr(Parameter.Type, TYPES[kind])


def load_spec(package: str, resource: str) -> dict[str, ParameterSpec]:
    """The parameter specification ``resource`` (a YAML file inside python package ``package``)."""
    raw = yaml.load(resources.files(package).joinpath(resource).read_text(), Loader=_LOADER)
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
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.parameter import Parameter

    values = {}
    for spec in specs.values():
        default = spec.default
        is_array = spec.type.endswith("_array")
        if default is None or (is_array and len(default) == 0):
            default = _ros_type(spec.type)  # statically typed, no value: an empty array unless overridden
        read_only = spec.name not in writable
        try:
            param = node.declare_parameter(spec.name, default, spec.descriptor(read_only))
        except InvalidParameterTypeException as exc:
            given = _GIVEN.search(str(exc))
            shown = f" = {_cut(given[1])} (of type {given[2].lower()})" if given else ""
            raise ParameterError(f"parameter '{spec.name}'{shown} is invalid: {spec.expected()}") from None
        except InvalidParameterValueException as exc:
            raise ParameterError(f"parameter '{spec.name}': {exc}") from None
        value = param.value
        if value is None:
            value = [] if is_array else None
            if is_array and not read_only:
                node.set_parameters([Parameter(spec.name, _ros_type(spec.type), [])])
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
