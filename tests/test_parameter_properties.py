"""Node parameters without ROS: every numeric parameter of every node has a unit and a range, and the
checks of vs_graph.params accept exactly the values inside it (Hypothesis against an oracle written
here from each spec's rules); vs_controllers.parameters.parameter_values and Servo refuse a bad set
with a ParameterError or ValueError naming the parameter, never another exception.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vs_controllers.parameters import SPECS as CONTROLLER_SPECS
from vs_controllers.parameters import parameter_values
from vs_controllers.servo import Servo
from vs_graph.params import ParameterError, ParameterSpec, load_spec

pytestmark = pytest.mark.unit

SPEC_FILES = {
    "controller nodes": ("vs_controllers", "parameters.yaml"),
    "sim_node": ("vs_sim", "parameters.yaml"),
    "camera_node": ("vs_sim", "camera_parameters.yaml"),
    "metrics_node": ("vs_metrics", "parameters.yaml"),
    "detector_node": ("vs_perception", "detector_parameters.yaml"),
}
ALL_SPECS = {node: load_spec(*where) for node, where in SPEC_FILES.items()}
EVERY_SPEC = [(node, spec) for node, specs in ALL_SPECS.items() for spec in specs.values()]
NUMERIC = ("double", "int", "double_array")
DOCS = Path(__file__).resolve().parents[1] / "docs" / "node-graph.md"


# --- the oracle: what each spec's rules allow, written from the rules' documentation ------------------

def allowed(spec: ParameterSpec, value) -> bool:
    """Whether ``value`` is within the documented rule of ``spec`` (vs_graph.params' module docstring)."""
    rules = spec.validation
    element = spec.type.removesuffix("_array")
    if spec.type.endswith("_array"):
        if not isinstance(value, (list, tuple)):
            return False
        items = list(value)
        if "size" in rules and len(items) not in rules["size"]:
            return False
    else:
        items = [value]
    for item in items:
        if isinstance(item, bool) != (element == "bool"):
            return False
        if element == "double":
            if not isinstance(item, (int, float)):
                return False
            try:
                item = float(item)
            except OverflowError:  # an int beyond every double
                return False
            if math.isnan(item) or (math.isinf(item) and rules.get("finite", True)):
                return False
        elif element == "int" and not isinstance(item, int):
            return False
        elif element == "string" and not isinstance(item, str):
            return False
        if element in ("double", "int"):
            if "gt" in rules and not item > rules["gt"] or "ge" in rules and not item >= rules["ge"]:
                return False
            if "lt" in rules and not item < rules["lt"] or "le" in rules and not item <= rules["le"]:
                return False
        if "one_of" in rules and item not in rules["one_of"]:
            return False
    return True


def bounds(spec: ParameterSpec) -> tuple[float, float]:
    rules = spec.validation
    low = rules.get("gt", rules.get("ge", -math.inf))
    high = rules.get("lt", rules.get("le", math.inf))
    return low, high


def element_values(spec: ParameterSpec) -> st.SearchStrategy:
    """Elements of a value of ``spec``: inside its range, on and just beyond each bound, non-finite,
    absurd, and of the wrong type."""
    element = spec.type.removesuffix("_array")
    wrong = st.none() | st.text(max_size=3) | st.booleans() | st.lists(st.integers(), max_size=2)
    if element in ("double", "int"):
        low, high = bounds(spec)
        edges = [b for b in (low, high) if math.isfinite(b)]
        if element == "double":
            near = [x for b in edges for x in (b, math.nextafter(b, -math.inf), math.nextafter(b, math.inf))]
            inside = st.floats(min_value=max(low, -1e12), max_value=min(high, 1e12), allow_nan=False)
            return (inside | st.sampled_from(near + [math.nan, math.inf, -math.inf, 1e300, -1e300, 0.0])
                    | st.integers(-10**3, 10**3) | st.just(10**400) | wrong)
        near = [int(x) for b in edges for x in (b - 1, b, b + 1)]
        inside = st.integers(int(max(low, -2**62)), int(min(high, 2**62)))
        return inside | st.sampled_from(near + [-2**63, 2**63 - 1, 2**64]) | st.floats(allow_nan=True) | wrong
    if element == "bool":
        return st.booleans() | st.integers(0, 1) | wrong
    choices = spec.validation.get("one_of")
    if choices:
        return st.sampled_from(choices) | st.text(max_size=8) | st.sampled_from([c.upper() for c in choices]) | wrong
    return st.text(max_size=12) | wrong


def spec_values(spec: ParameterSpec) -> st.SearchStrategy:
    if not spec.type.endswith("_array"):
        return element_values(spec)
    sizes = spec.validation.get("size", [0, 1, 2, 4])
    return (st.integers(0, 8).flatmap(lambda n: st.lists(element_values(spec), min_size=n, max_size=n))
            | st.sampled_from(sizes).flatmap(lambda n: st.lists(element_values(spec), min_size=n, max_size=n))
            | element_values(spec))


# --- the specifications ----------------------------------------------------------------------------

@pytest.mark.parametrize("node, spec", EVERY_SPEC, ids=[f"{n}:{s.name}" for n, s in EVERY_SPEC])
def test_every_numeric_parameter_has_a_unit_and_a_range_that_holds_its_default(node, spec):
    """A lower and an upper bound (an upper one may be left out only where .inf is a value, finite:
    false); a unit for every real-valued one; the default inside its rule."""
    assert allowed(spec, spec.check(spec.default if spec.default is not None else []))
    if spec.type not in NUMERIC:
        return
    low, high = bounds(spec)
    assert math.isfinite(low), f"{node}: {spec.name} has no lower bound"
    assert math.isfinite(high) or spec.validation.get("finite") is False, f"{node}: {spec.name} has no upper bound"
    if spec.type.startswith("double"):
        assert spec.unit, f"{node}: {spec.name} has no unit"


def test_the_parameter_ranges_are_documented_in_the_node_graph_document():
    """docs/node-graph.md "Parameter ranges": one row per numeric parameter with its unit and rule."""
    text = DOCS.read_text()
    assert "## Parameter ranges" in text
    rows = {}
    for line in text.split("## Parameter ranges", 1)[1].splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[1].startswith("`"):
            rows[(cells[0], cells[1].strip("`"))] = (cells[2], cells[3])
    expected = {(node, s.name): (s.unit or "-", s.rule_text()) for node, s in EVERY_SPEC if s.type in NUMERIC}
    assert rows == expected


# --- the checks: exactly the documented values pass ------------------------------------------------

@settings(max_examples=50)
@given(data=st.data())
def test_a_value_passes_its_check_exactly_when_the_documented_rule_allows_it(data):
    node, spec = data.draw(st.sampled_from(EVERY_SPEC), label="parameter")
    value = data.draw(spec_values(spec), label="value")
    try:
        checked = spec.check(value)
    except ParameterError as exc:
        assert f"parameter '{spec.name}'" in str(exc) and "\n" not in str(exc)
        assert not allowed(spec, value), f"{node}: {spec.name} = {value!r} refused: {exc}"
        return
    assert allowed(spec, value), f"{node}: {spec.name} = {value!r} accepted as {checked!r}"
    assert allowed(spec, checked)
    if spec.type.endswith("_array"):
        assert isinstance(checked, tuple) and len(checked) == len(value)


def inside_values(spec: ParameterSpec) -> st.SearchStrategy:
    """Values within the rule of ``spec`` (the oracle agrees), for sets that should mostly pass."""
    rules = spec.validation
    element = spec.type.removesuffix("_array")
    low, high = bounds(spec)
    if element == "double":
        values = st.floats(low, high, exclude_min="gt" in rules, exclude_max="lt" in rules, allow_nan=False,
                           allow_infinity=rules.get("finite") is False)
    elif element == "int":
        values = st.integers(int(low), int(min(high, 2**62)))
    elif element == "bool":
        values = st.booleans()
    elif "one_of" in rules:
        values = st.sampled_from(rules["one_of"])
    else:
        values = st.just(spec.default) | st.text(max_size=4)
    if not spec.type.endswith("_array"):
        return values
    sizes = st.sampled_from(rules["size"]) if "size" in rules else st.integers(0, 6)
    return sizes.flatmap(lambda n: st.lists(values, min_size=n, max_size=n))


def override_sets(values=spec_values, unknown_names=True) -> st.SearchStrategy:
    """Overrides of a few controller parameters (and, with ``unknown_names``, sometimes a name that is none)."""
    known = st.sampled_from(sorted(CONTROLLER_SPECS)).flatmap(lambda n: st.tuples(st.just(n), values(CONTROLLER_SPECS[n])))
    unknown = st.tuples(st.sampled_from(["comand_timeout_s", "gain", "use_sim_time", ""]), st.floats())
    entries = st.one_of(known, known, known, unknown) if unknown_names else known
    return st.lists(entries, max_size=4).map(dict)


@settings(max_examples=50)
@given(overrides=override_sets())
def test_controller_parameter_sets_are_within_their_ranges_or_refused_by_name(overrides):
    """parameter_values (what vs-bag replay reads a bag's parameters with): every accepted set is within
    the documented ranges, every refused one names a parameter of the set that is outside them."""
    try:
        values = parameter_values(overrides)
    except ParameterError as exc:
        named = re.findall(r"parameter '([^']*)'|not a controller parameter: ([^;]*)", str(exc))
        names = {a or b for a, b in named} | {n.strip() for _, b in named for n in b.split(",") if b}
        bad = {n for n, v in overrides.items() if n not in CONTROLLER_SPECS or not allowed(CONTROLLER_SPECS[n], v)}
        assert names & bad, f"{exc} names none of {sorted(bad)}"
        return
    assert set(values) == set(CONTROLLER_SPECS)
    assert all(allowed(CONTROLLER_SPECS[n], v) for n, v in values.items())
    assert all(values[n] == (tuple(v) if isinstance(v, list) else v) for n, v in overrides.items())


@settings(max_examples=50)
@given(overrides=override_sets(inside_values, unknown_names=False) | override_sets(), method=st.sampled_from(["ibvs", "2.5d", "kd", "pcsh"]))
def test_a_servo_is_built_from_every_accepted_set_or_refused_naming_its_parameters(overrides, method):
    """The rules between parameters (command_timeout_s longer than a control period, goal arrays of one
    length) are refused with a ValueError naming them; nothing else escapes (1e300 s overflowed)."""
    try:
        values = parameter_values(overrides)
    except ParameterError:
        return
    try:
        servo = Servo(method, values)
    except ValueError as exc:
        assert "parameter" in str(exc) and "\n" not in str(exc)
        return
    assert servo.timeout_ns == int(values["command_timeout_s"] * 1e9)
    assert values["command_timeout_s"] > 1.0 / values["control_rate_hz"]


def test_a_scalar_for_an_array_parameter_is_refused_not_taken_as_empty():
    """``gains: 0.0`` (or None) was read as no gains (the calibrated ones), ``gains: 0.5`` raised a TypeError."""
    for value in (0.0, 0.5, "0.1", None):
        with pytest.raises(ParameterError, match=r"parameter 'gains' = .* \(of type \w+\) is invalid: expected a double_array"):
            parameter_values({"gains": value})
    assert parameter_values({"gains": []})["gains"] == ()


@pytest.mark.parametrize("node", ["sim_node", "camera_node", "controller nodes"])
def test_the_nodes_take_the_scene_values_the_command_line_takes(node):
    """A sweep's scene values (vs_core's bounds) start every node: a node refusing one would end its
    episodes as node_died."""
    from vs_core.camera import FOCAL_PX_RANGE
    from vs_core.scene import GOAL_DEPTH_M_RANGE, TARGET_SIZE_M_RANGE

    specs = ALL_SPECS[node]
    for name, bounds in (("focal_px", FOCAL_PX_RANGE), ("target_size_m", TARGET_SIZE_M_RANGE),
                         ("goal_depth_m", GOAL_DEPTH_M_RANGE)):
        if name in specs:
            assert (specs[name].validation.get("ge"), specs[name].validation.get("le")) == bounds, name


def test_the_simulator_runs_at_every_rate_the_command_line_takes():
    from vs_orchestrator.config import RATE_HZ_RANGE

    rule = ALL_SPECS["sim_node"]["rate_hz"].validation
    assert rule["le"] >= RATE_HZ_RANGE[1] and rule.get("gt", rule.get("ge")) <= RATE_HZ_RANGE[0]
