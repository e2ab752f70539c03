"""Command limits checked exactly at and just past each limit of every servo of the shipped scenes.

The expected limits are the scene files' own numbers (degrees, mm) converted here, not the
validator's or the scene loader's SI values.  ``CommandValidator`` accepts a position within a
round-off tolerance of a limit (and clamps it onto the limit) and rejects the next float past it.
"""

from __future__ import annotations

import math

import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import SCENES
from rads_model.commands import CommandRejected, CommandValidator
from rads_model.scene import load_scene, parse_scene

#: The validator's round-off allowance past a limit, in SI units (rad or m): 1 nrad, 1 nm.
TOLERANCE = 1e-9


def scene_limits(path) -> dict[str, tuple[str, float, float]]:
    """name -> (kind, low, high) in SI, from the YAML text: degrees (cell limits by default) or mm."""
    data = yaml.safe_load(path.read_text())
    cell = data["cell"]
    limits = {}
    for actuator in data.get("actuators", []):
        if actuator.get("kind", "expanding") == "expanding":
            low_deg = actuator.get("min_deg", cell.get("angle_min_deg", 0.0))
            high_deg = actuator.get("max_deg", cell.get("angle_max_deg", 60.0))
            limits[actuator["name"]] = ("expanding", low_deg * math.pi / 180, high_deg * math.pi / 180)
        else:
            limits[actuator["name"]] = ("linear", actuator["min_mm"] / 1000, actuator["max_mm"] / 1000)
    return limits


SHIPPED = {path.name: scene_limits(path) for path in sorted(SCENES.glob("*.yaml"))}
JOINTS = [(scene, name) for scene, limits in SHIPPED.items() for name in limits]
VALIDATORS = {scene: CommandValidator(load_scene(SCENES / scene)) for scene in SHIPPED if SHIPPED[scene]}


def test_the_shipped_scenes_have_both_kinds_of_joint():
    kinds = {kind for limits in SHIPPED.values() for kind, _, _ in limits.values()}
    assert kinds == {"expanding", "linear"}
    for scene, validator in VALIDATORS.items():
        assert set(validator.joint_names) == set(SHIPPED[scene])


def _accepts(validator, name, value) -> float:
    before = validator.accepted
    command = validator.validate([name], [value])
    assert validator.accepted == before + 1 and list(command) == [name]
    return command[name]


def _rejects(validator, name, value) -> None:
    before = dict(validator.rejected)
    with pytest.raises(CommandRejected) as info:
        validator.validate([name], [value])
    assert info.value.kind == "out_of_range" and name in str(info.value)
    assert validator.rejected["out_of_range"] == before.get("out_of_range", 0) + 1


@pytest.mark.parametrize("scene, name", JOINTS, ids=[f"{s}:{n}" for s, n in JOINTS])
def test_exactly_at_within_tolerance_of_and_just_past_each_limit(scene, name):
    validator = CommandValidator(load_scene(SCENES / scene))
    kind, low, high = SHIPPED[scene][name]
    assert low < high
    # at the limits: accepted unchanged
    assert _accepts(validator, name, low) == low
    assert _accepts(validator, name, high) == high
    # within the round-off tolerance outside: accepted and clamped onto the limit
    assert _accepts(validator, name, low - TOLERANCE) == low
    assert _accepts(validator, name, high + TOLERANCE) == high
    assert _accepts(validator, name, math.nextafter(low, -math.inf)) == low
    assert _accepts(validator, name, math.nextafter(high, math.inf)) == high
    # the next float past the tolerance: rejected
    _rejects(validator, name, math.nextafter(low - TOLERANCE, -math.inf))
    _rejects(validator, name, math.nextafter(high + TOLERANCE, math.inf))
    # the unit matters: a limit read as mm or degrees instead of m or rad would be far off
    _rejects(validator, name, high * (1000 if kind == "linear" else 180 / math.pi))
    assert validator.accepted == 6 and validator.rejected == {"out_of_range": 3}


def _joint_and_value(inside: bool):
    def build(joint):
        scene, name = joint
        _, low, high = SHIPPED[scene][name]
        if inside:
            values = st.floats(low - TOLERANCE, high + TOLERANCE)
        else:
            values = st.floats(max_value=math.nextafter(low - TOLERANCE, -math.inf), allow_infinity=False) \
                | st.floats(min_value=math.nextafter(high + TOLERANCE, math.inf), allow_infinity=False)
        return st.tuples(st.just(joint), values)
    return st.sampled_from(JOINTS).flatmap(build)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_joint_and_value(inside=True))
def test_any_position_within_the_limits_and_tolerance_is_accepted_and_clamped(joint_value):
    (scene, name), value = joint_value
    _, low, high = SHIPPED[scene][name]
    assert _accepts(VALIDATORS[scene], name, value) == min(max(value, low), high)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_joint_and_value(inside=False))
def test_any_position_past_a_limit_and_its_tolerance_is_rejected(joint_value):
    (scene, name), value = joint_value
    _rejects(VALIDATORS[scene], name, value)


def test_one_joint_past_its_limit_rejects_the_whole_command():
    scene = "bench_3x3_firmware.yaml"
    validator = CommandValidator(load_scene(SCENES / scene))
    limits = SHIPPED[scene]
    names = list(limits)
    positions = [limits[n][2] for n in names]  # every joint at its upper limit: fine
    assert validator.validate(names, positions) == dict(zip(names, positions))
    linear = next(n for n in names if limits[n][0] == "linear")
    positions[names.index(linear)] = math.nextafter(limits[linear][2] + TOLERANCE, math.inf)
    with pytest.raises(CommandRejected, match=f"joint '{linear}'"):
        validator.validate(names, positions)
    assert validator.accepted == 1 and validator.rejected == {"out_of_range": 1}


MINIMAL = """
name: limits
lattice: {{rows: 2, cols: 2}}
cell: {{side_mm: 35, thickness_mm: 6, backlash_mm: 3.5, angle_min_deg: 0, angle_max_deg: 90}}
actuators:
  - {{name: turn, id: 1, cell: [0, 0], min_deg: {low_deg}, max_deg: {high_deg}}}
  - {{name: lift, id: 2, cell: [1, 1], kind: linear, min_mm: {low_mm}, max_mm: {high_mm}}}
"""


@settings(max_examples=100, deadline=None)
@given(st.data())
def test_limits_of_any_scene_are_converted_from_degrees_and_mm(data):
    """Arbitrary limits (two decimals, as a user types them): the units and the sides are right."""
    low_deg, high_deg = (n / 100 for n in sorted(data.draw(st.sets(st.integers(0, 9000), min_size=2, max_size=2))))
    low_mm, high_mm = (n / 100 for n in sorted(data.draw(st.sets(st.integers(0, 50_000), min_size=2, max_size=2))))
    validator = CommandValidator(parse_scene(MINIMAL.format(low_deg=low_deg, high_deg=high_deg,
                                                            low_mm=low_mm, high_mm=high_mm)))
    for name, low, high in (("turn", low_deg * math.pi / 180, high_deg * math.pi / 180),
                            ("lift", low_mm / 1000, high_mm / 1000)):
        # the decimal limits themselves (the loader's conversion may round them differently by an ulp,
        # well within the tolerance)
        assert _accepts(validator, name, low) == pytest.approx(low, abs=1e-15)
        assert _accepts(validator, name, high) == pytest.approx(high, abs=1e-15)
        _rejects(validator, name, low - 2 * TOLERANCE)
        _rejects(validator, name, high + 2 * TOLERANCE)
