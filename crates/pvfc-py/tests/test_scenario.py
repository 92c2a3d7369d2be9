"""Scenarios: loading, TOML round trips, attribute access, and overrides validated as the command
line validates them (ScenarioError naming the field, never a crash)."""

import numpy as np
import pytest

import pvfc


def test_load_round_trip_and_attributes(tmp_path):
    assert "paper-sim" in pvfc.scenarios() and "ur5-3d" in pvfc.scenarios()
    s = pvfc.Scenario.load("paper-sim")
    assert s.name == "paper-sim" and s.duration == 3.0
    assert s.rhc.horizon == 0.02 and s.rhc.steps == 20 and s.weights.rho == 1.0
    assert s.arm.model == "planar2"
    assert pvfc.Scenario.from_toml(s.to_toml()) == s
    assert pvfc.Scenario.from_dict(s.to_dict()) == s
    path = s.save(tmp_path / "s.toml")
    assert pvfc.Scenario.load(path) == s
    assert "rhc" in dir(s) and "horizon" in dir(s.rhc)
    import pickle

    assert pickle.loads(pickle.dumps(s.replace(**{"rhc.horizon": 0.25}))).rhc.horizon == 0.25


@pytest.mark.parametrize("name", pvfc.scenarios())
def test_every_embedded_scenario_round_trips(name):
    s = pvfc.Scenario.load(name)
    assert pvfc.Scenario.from_dict(s.to_dict()) == s
    assert pvfc.Scenario.from_toml(s.to_toml()) == s
    assert s.replace() == s


def test_assignment_and_replace_are_validated():
    s = pvfc.Scenario.load("paper-sim")
    s.rhc.horizon = 0.5
    s.initial.q = np.array([0.1, -0.2])
    s.duration = np.float64(1.5)
    assert s.rhc.horizon == 0.5 and s.initial.q == [0.1, -0.2] and s.duration == 1.5
    t = s.replace(**{"rhc.steps": 40, "weights.rho": 5.0})
    assert (t.rhc.steps, t.weights.rho) == (40, 5.0)
    assert (s.rhc.steps, s.weights.rho) == (20, 1.0), "replace leaves the original alone"


@pytest.mark.parametrize(
    "path, value, message",
    [
        ("rhc.horizon", -0.5, "positive"),
        ("duration", 0.0, "positive"),
        ("duration", float("nan"), "finite"),
        ("rhc.steps", "many", "invalid type"),
        ("rhc.steps", 2.5, "invalid type"),
        ("rhc.horizn", 1.0, "unknown field"),
        ("timing.servo_period", 0.00123, "multiple"),
        ("initial.q", [0.1], "2 entries"),
        ("camera.focal_length_px", -1, "positive"),
    ],
)
def test_bad_values_raise_scenario_error_naming_the_field(path, value, message):
    s = pvfc.Scenario.load("paper-sim")
    before = s.to_dict()
    with pytest.raises(pvfc.ScenarioError) as e:
        s.replace(**{path: value})
    assert isinstance(e.value, ValueError)
    assert e.value.field is not None and e.value.field.startswith(path), (e.value.field, str(e.value))
    assert message in str(e.value), str(e.value)
    with pytest.raises(pvfc.ScenarioError):
        head, _, last = path.rpartition(".")
        setattr(s._get(head) if head else s, last, value)
    assert s.to_dict() == before, "a refused assignment leaves the scenario unchanged"


def test_the_command_lines_messages_for_the_same_mistake(cli, tmp_path):
    s = pvfc.Scenario.load("paper-sim")
    with pytest.raises(pvfc.ScenarioError) as e:
        s.replace(**{"rhc.horizon": -1.0})
    try:
        cli("simulate", "--horizon", -1, "--out", tmp_path / "x")
    except AssertionError as failure:
        cli_message = str(failure)
    else:
        raise AssertionError("the CLI accepted a negative horizon")
    assert str(e.value) in cli_message, (str(e.value), cli_message)


def test_bad_arguments_and_files_raise_scenario_error(tmp_path):
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.Scenario.load("no-such-scenario")
    assert e.value.field is None and "unknown scenario" in str(e.value)
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.Scenario.from_toml("name = 'x'\nduration = [")
    assert "scenario" in str(e.value)
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.simulate("paper-sim", controller="pid")
    assert e.value.field == "controller"
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.simulate("paper-sim", vision="lidar")
    assert e.value.field == "vision"
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.simulate("paper-sim", duration=-1.0)
    assert e.value.field == "duration"
    with pytest.raises(AttributeError):
        pvfc.Scenario.load("paper-sim").rhc.no_such_field
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.Scenario.load("paper-sim").replace(**{"duration.x": 1.0})
    assert e.value.field == "duration.x" and "not a table" in str(e.value)
    with pytest.raises(TypeError):
        pvfc.simulate(42)


def test_a_rust_panic_is_a_python_exception():
    with pytest.raises(RuntimeError) as e:
        pvfc._pvfc._panic_for_test("deliberate")
    assert "deliberate" in str(e.value) and "internal error" in str(e.value)
    # The interpreter and the library are still fine.
    assert pvfc.simulate("paper-sim", controller="passivity", duration=0.05).status == "complete"
