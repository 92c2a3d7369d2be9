"""`pvfc.solve` prints what `pvfc solve` prints; `pvfc.Robot` gives what `pvfc robot show` gives."""

import numpy as np
import pytest

import pvfc
from conftest import without_timing


def test_solve_equals_the_command_lines(cli):
    import json

    args = dict(horizon=0.1, steps=10, rho=1.0)
    printed = json.loads(cli("solve", "--horizon", 0.1, "--steps", 10, "--rho", 1))
    solution = pvfc.solve("paper-sim", **args)
    assert without_timing(solution.to_dict()) == without_timing(printed)
    assert solution.u.shape == (10, 2 + 12)
    assert np.array_equal(solution.u, np.asarray(printed["u"]))
    assert solution.x["q"].shape == (11, 2)
    assert np.array_equal(solution.x["p_ec"][3], printed["x"][3]["p_ec"])
    assert solution.residual < 1e-10 and solution.second_order["is_minimum"]
    assert solution.cost == printed["cost"]


def test_solve_at_a_later_state_and_its_errors(cli):
    import json

    printed = json.loads(cli("solve", "--at", 0.05, "--horizon", 0.05, "--steps", 5))
    solution = pvfc.solve("paper-sim", at=0.05, horizon=0.05, steps=5)
    assert without_timing(solution.to_dict()) == without_timing(printed)
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.solve("paper-sim", at=-1.0)
    assert e.value.field == "at"
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.solve("paper-sim", steps=0)
    assert e.value.field.startswith("rhc.steps")


@pytest.mark.parametrize("model", ["puma560", "ur5", "planar2", "elbow3", "panda"])
def test_robot_quantities_equal_robot_show(cli, model):
    import json

    robot = pvfc.Robot(model)
    rng = np.random.default_rng(7)
    q = rng.uniform(-1.5, 1.5, robot.dof)
    dq = rng.uniform(-1.0, 1.0, robot.dof)
    fmt = lambda v: ",".join(repr(float(x)) for x in v)
    shown = json.loads(cli("robot", "show", model, "--q", fmt(q), "--dq", fmt(dq)))
    assert shown["dof"] == robot.dof
    assert robot.show(q, dq) == shown
    assert np.array_equal(robot.mass_matrix(q), np.asarray(shown["mass_matrix"]))
    assert np.array_equal(robot.gravity(q), np.asarray(shown["gravity"]))
    assert np.array_equal(robot.coriolis(q, dq), np.asarray(shown["coriolis_times_dq"]))
    assert np.allclose(robot.coriolis_matrix(q, dq) @ dq, robot.coriolis(q, dq), rtol=1e-12, atol=1e-12)
    assert np.array_equal(robot.hand_pose(q), np.asarray(shown["hand_pose"]))
    assert robot.limits == shown["joint_limits"]
    m = robot.mass_matrix(q)
    assert np.allclose(m, m.T, atol=1e-12) and np.all(np.linalg.eigvalsh(m) > 0)


def _hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


@pytest.mark.parametrize("model", ["puma560", "ur5"])
def test_the_body_jacobian_is_the_derivative_of_the_hand_pose(model):
    robot = pvfc.Robot(model)
    q = np.linspace(-0.8, 0.9, robot.dof)
    j = robot.jacobian(q)
    assert j.shape == (6, robot.dof)
    g = robot.hand_pose(q)
    h = 1e-6
    for i in range(robot.dof):
        dq = np.zeros(robot.dof)
        dq[i] = h
        # g⁻¹ (g(q + h e_i) − g(q − h e_i)) / 2h = [ω̂ v; 0 0] in the hand frame.
        d = np.linalg.inv(g) @ (robot.hand_pose(q + dq) - robot.hand_pose(q - dq)) / (2 * h)
        v, w = d[:3, 3], np.array([d[2, 1], d[0, 2], d[1, 0]])
        assert np.allclose(j[:3, i], v, atol=1e-7), (i, j[:3, i], v)
        assert np.allclose(j[3:, i], w, atol=1e-7), (i, j[3:, i], w)
        assert np.allclose(d[:3, :3], _hat(w), atol=1e-7)


def test_robot_errors_name_the_argument(tmp_path):
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.Robot("no-such-arm")
    assert e.value.field == "arm.source"
    robot = pvfc.Robot("puma560")
    with pytest.raises(pvfc.ScenarioError) as e:
        robot.mass_matrix([0.0, 1.0])
    assert e.value.field == "q" and "6 values" in str(e.value)
    with pytest.raises(pvfc.ScenarioError) as e:
        robot.coriolis(np.zeros(6), [0, 0, float("nan"), 0, 0, 0])
    assert e.value.field == "dq[2]"
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/>")
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.Robot(bad)
    assert e.value.field == "arm.source"
