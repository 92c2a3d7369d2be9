"""The vision front end: render → detect recovers the projected dots; track converges."""

import numpy as np
import pytest

import pvfc


def _rotation(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _pose(position, axis=(0, 0, 1), angle=0.0):
    g = np.eye(4)
    g[:3, :3] = _rotation(axis, angle)
    g[:3, 3] = position
    return g


def _projected(s, g_co):
    """The dots' pixel positions by the pinhole model (model §3), computed here independently."""
    side = s.target.side
    h = side / 2
    points = np.array([[h, h, 0], [-h, h, 0], [-h, -h, 0], [h, -h, 0]], dtype=float)
    p_c = (g_co[:3, :3] @ points.T).T + g_co[:3, 3]
    lam = s.camera.focal_length_px
    w, hgt = s.camera.image_size
    return np.column_stack([lam * p_c[:, 0] / p_c[:, 2] + w / 2, lam * p_c[:, 1] / p_c[:, 2] + hgt / 2])


def test_render_then_detect_recovers_the_dots():
    s = pvfc.Scenario.load("paper-sim")
    depth = -1.0 if s.camera.looks_along == "-z" else 1.0
    g_co = _pose([0.03, -0.02, depth], axis=(0.2, 1.0, 0.1), angle=0.3)
    image = pvfc.render(s, g_co)
    w, h = s.camera.image_size
    assert image.dtype == np.uint8 and image.shape == (h, w)
    centroids = pvfc.detect(image, s)
    assert centroids.shape == (4, 2)
    expected = _projected(s, g_co)
    # Match each expected dot to its nearest detection.
    errors = [np.min(np.linalg.norm(centroids - e, axis=1)) for e in expected]
    assert max(errors) < 0.1, f"centroid errors {errors} px"
    assert np.array_equal(pvfc.render(s, g_co), image), "the same seed renders the same frame"


def test_render_default_pose_and_bad_input():
    s = pvfc.Scenario.load("paper-sim")
    image = pvfc.render(s)
    assert pvfc.detect(image).shape == (4, 2)
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.render(s, np.eye(3))
    assert e.value.field == "pose"
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.render(s, np.diag([2.0, 1.0, 1.0, 1.0]))
    assert e.value.field == "pose" and "rotation" in str(e.value)
    with pytest.raises(pvfc.ScenarioError) as e:
        pvfc.detect(image.astype(float))
    assert e.value.field == "image"
    blank = np.full((480, 640), 200, dtype=np.uint8)
    assert pvfc.detect(blank).shape == (0, 2)


def test_track_over_rendered_frames_converges_to_the_pose():
    s = pvfc.Scenario.load("paper-sim")
    start = s.replace()  # a copy
    image = pvfc.render(start)
    frames = [image] * 40
    rows = pvfc.track(frames, start, frame_period=1e-3, gain=300.0)
    assert rows["status"] == ["ok"] * 40
    assert rows["position"].shape == (40, 3) and rows["estimation_error"].shape == (40, 6)
    e = np.linalg.norm(rows["estimation_error"], axis=1)
    assert e[-1] < 1e-3 * e[0], f"‖e_e‖ went from {e[0]:.3e} to {e[-1]:.3e}"
    with pytest.raises(pvfc.ScenarioError) as err:
        pvfc.track(frames, start, gain=[1.0, 2.0])
    assert err.value.field == "gain"
    rows = pvfc.track([image, np.zeros((10, 10), np.uint8)], start)
    assert rows["status"][1] == "skipped:unreadable"
    with pytest.raises(pvfc.PvfcError):
        pvfc.track([np.zeros((10, 10), np.uint8)], start, strict=True)
