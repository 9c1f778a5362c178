"""The turn check: free space, coverage and the descriptors' agreement on hand-made points, a box
that only its descriptors can turn back, and a shoe registered turned round put back by what the
camera sees.

The shoe: procedural shoe 0 of the ci profile standing on a table, its depth rendered exactly
(``SceneRenderer``) at 160x120 from about 0.6 m above and beside it. The template is that shoe's own
surface, sampled with Open3D, in its object frame, with descriptors that lie (heel for toe), so its
tests weigh the geometry alone (``turn_check.agreement_weight`` 0).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import open3d as o3d
import pytest

from shoepose.config import compose
from shoepose.geometry.camera import PinholeCamera
from shoepose.geometry.transforms import invert_transform, look_at, make_transform, rotation_angle_deg
from shoepose.pose import turn_check
from shoepose.pose.hypotheses import principal_turns
from shoepose.pose.observation import Observation, observe
from shoepose.pose.registration import Template, register, subsample_template
from shoepose.pose.turn_check import (
    DepthView,
    check_turns,
    coverage,
    descriptor_agreement,
    estimate_score,
    free_space_fraction,
)
from shoepose.synth.renderer import Light, PlacedObject, SceneRenderer, Table
from shoepose.synth.shoes import generate_shoe

CAMERA = PinholeCamera(160, 120, 131.25, 131.25, 79.5, 59.5)
LIGHT = Light(np.array([0.0, 0.0, 1.0]), intensity=0.8, ambient=0.3, shadows=False)
TABLE = Table(2.0, "plain", (0.6, 0.6, 0.6), (0.5, 0.5, 0.5), 0.3, 0)


def _point_at_pixel(u: float, v: float, z_m: float) -> list[float]:
    return [(u - CAMERA.cx) * z_m / CAMERA.fx, (v - CAMERA.cy) * z_m / CAMERA.fy, z_m]


def test_free_space_counts_the_points_in_front_of_the_reading():
    depth_m = np.ones((CAMERA.height, CAMERA.width))
    depth_m[10, 20] = 0.0  # no reading there
    points = np.array(
        [
            _point_at_pixel(80, 60, 0.5),  # 0.5 m in front of the 1 m reading: in free space
            _point_at_pixel(80, 60, 0.995),  # within the 1 cm margin of it
            _point_at_pixel(80, 60, 1.5),  # behind it: hidden, not contradicted
            _point_at_pixel(20, 10, 0.5),  # on the pixel without a reading
            _point_at_pixel(400, 60, 0.5),  # outside the image
            [0.0, 0.0, -0.5],  # behind the camera
        ]
    )
    view = DepthView(CAMERA, depth_m)
    assert free_space_fraction(points, view, 0.01) == pytest.approx(1 / 6)
    assert free_space_fraction(points, view, 0.6) == 0.0
    with pytest.raises(ValueError, match=r"depth_m: expected shape \(120, 160\) to match the camera, got \(10, 10\)"):
        DepthView(CAMERA, np.ones((10, 10)))
    with pytest.raises(ValueError, match=r"points_camera_m: expected shape \(M, 3\) with M >= 1, got \(0, 3\)"):
        free_space_fraction(np.zeros((0, 3)), view, 0.01)


def test_the_score_is_the_fitness_less_the_weighted_free_space_fraction():
    """A pose with one of its four points in front of the reading scores its fitness less the weight
    x 1/4; without the frame's depth, or at weight 0, the fitness itself."""
    depth_m = np.ones((CAMERA.height, CAMERA.width))
    points = np.array([_point_at_pixel(80, 60, 0.5)] + [_point_at_pixel(u, 60, 1.0) for u in (40, 60, 100)])
    view = DepthView(CAMERA, depth_m)
    oracle = compose(["profile=ci"]).registration.oracle
    cfg = dataclasses.replace(oracle, score=dataclasses.replace(oracle.score, free_space_weight=2.0))
    assert estimate_score(points, 0.7, view, cfg) == pytest.approx(0.7 - 2.0 / 4)
    assert estimate_score(points, 0.7, None, cfg) == 0.7
    unweighted = dataclasses.replace(cfg, score=dataclasses.replace(cfg.score, free_space_weight=0.0))
    assert estimate_score(points, 0.7, view, unweighted) == 0.7


def test_coverage_is_the_fraction_of_observation_points_near_the_template():
    template = np.zeros((1, 3))
    observed = np.array([[0.0, 0.0, 0.0], [0.005, 0.0, 0.0], [0.05, 0.0, 0.0]])
    assert coverage(template, observed, 0.01) == pytest.approx(2 / 3)
    assert coverage(template, np.zeros((0, 3)), 0.01) == 0.0


def _observation(points_m, descriptors) -> Observation:
    normals = np.tile([0.0, 0.0, -1.0], (len(points_m), 1))
    return Observation(np.asarray(points_m, dtype=float), np.asarray(descriptors, dtype=float), normals, "ok")


def test_agreement_weights_each_covered_point_by_its_descriptor_distance():
    """Three observation points: on vertex 0 with its descriptor (1), 5 mm from vertex 1 with a
    descriptor one sigma off (exp(-1/2)), 5 cm from both (0)."""
    template = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    descriptors_template = np.array([[0.0, 0.0], [1.0, 1.0]])
    points = [[0.0, 0.0, 0.0], [0.105, 0.0, 0.0], [0.05, 0.05, 0.0]]
    observed = _observation(points, [[0.0, 0.0], [1.0, 1.1], [0.0, 0.0]])
    agreement = descriptor_agreement(template, descriptors_template, observed, 0.01, 0.1)
    assert agreement == pytest.approx((1.0 + np.exp(-0.5)) / 3)
    nothing_seen = _observation(np.zeros((0, 3)), np.zeros((0, 2)))
    assert descriptor_agreement(template, descriptors_template, nothing_seen, 0.01, 0.1) == 0.0
    with pytest.raises(ValueError, match=r"descriptors_template: expected shape \(2, 2\) .* got \(2, 3\)"):
        descriptor_agreement(template, np.zeros((2, 3)), observed, 0.01, 0.1)


def _box_surface_m(size_m: tuple[float, float, float], step_m: float = 0.005) -> np.ndarray:
    """Points on a regular grid over the six faces of a box centred on the origin, symmetric about it."""
    half = np.asarray(size_m) / 2
    faces = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        u, v = (np.linspace(-half[a], half[a], int(round(2 * half[a] / step_m)) + 1) for a in others)
        grid = np.stack(np.meshgrid(u, v, indexing="ij"), axis=-1).reshape(-1, 2)
        for sign in (-1.0, 1.0):
            face = np.zeros((len(grid), 3))
            face[:, others], face[:, axis] = grid, sign * half[axis]
            faces.append(face)
    return np.unique(np.concatenate(faces).round(9), axis=0)


def test_the_descriptors_turn_back_what_the_geometry_cannot_tell():
    """A 30 x 12 x 8 cm box is its own shape turned end for end, so coverage and free space (no depth
    readings here) tie and the pose itself is kept, turned; the descriptors' agreement turns it back."""
    points = _box_surface_m((0.30, 0.12, 0.08))
    descriptors = (points - points.min(axis=0)) / np.ptp(points, axis=0)
    normals = np.zeros_like(points)  # unused: no refinement here
    T_true = make_transform(np.eye(3), [0.0, 0.0, 0.8])
    observation = _observation(points + T_true[:3, 3], descriptors)
    view = DepthView(CAMERA, np.zeros((CAMERA.height, CAMERA.width)))
    T_turned = T_true @ make_transform(np.diag([-1.0, -1.0, 1.0]), [0.0, 0.0, 0.0])  # 180 deg about z
    don = compose(["profile=ci"]).registration.don
    base = dataclasses.replace(
        don,
        refine=dataclasses.replace(don.refine, enabled=False),
        turn_check=dataclasses.replace(don.turn_check, turns="half_turns"),
        multilink=dataclasses.replace(don.multilink, sigma_descriptor=0.1),
    )
    for weight, expected in ((0.0, T_turned), (1.0, T_true)):
        settings = dataclasses.replace(base, turn_check=dataclasses.replace(base.turn_check, agreement_weight=weight))
        T, _ = check_turns(points, normals, descriptors, np.zeros(3), observation, view, T_turned, 1.0, settings)
        np.testing.assert_allclose(T, expected, atol=1e-9, err_msg=f"agreement_weight {weight}")


@pytest.fixture(scope="module")
def standing_shoe():
    """(template, T_true (camera from template), observation, view, settings) of the rendered shoe."""
    cfg = compose(["profile=ci"])
    mesh = generate_shoe(0, cfg.objects.procedural)
    height_m = np.ptp(mesh.vertices_m[:, 2])
    T_world_object = make_transform(np.eye(3), [0.0, 0.0, height_m / 2 + 1e-4])  # the sole on the table
    T_world_camera = look_at([0.3, -0.35, 0.45], [0.0, 0.0, height_m / 2])
    out = SceneRenderer([PlacedObject(1, mesh, T_world_object)], TABLE, (0, 0, 0)).render(
        CAMERA, T_world_camera, LIGHT, np.random.default_rng(0)
    )
    vertices, triangles = o3d.utility.Vector3dVector(mesh.vertices_m), o3d.utility.Vector3iVector(mesh.triangles)
    surface = o3d.geometry.TriangleMesh(vertices, triangles)
    surface.compute_triangle_normals()
    o3d.utility.random.seed(0)
    samples = surface.sample_points_uniformly(2000, use_triangle_normal=True)
    points = np.asarray(samples.points)
    # descriptors that swap heel and toe, and left and right: the shoe turned by 180 deg about its
    # vertical axis has the descriptors of the shoe as it stands
    low, high = points.min(axis=0), points.max(axis=0)
    descriptors = (points - low) / (high - low)
    descriptors[:, :2] = 1.0 - descriptors[:, :2]
    don = cfg.registration.don
    settings = dataclasses.replace(
        don,
        multilink=dataclasses.replace(don.multilink, sigma_descriptor=0.05),
        # the rotation group: its 23 turns, screened unless the test says otherwise
        turn_check=dataclasses.replace(don.turn_check, turns="rotation_group", agreement_weight=0.0),
    )
    template = subsample_template(Template(points, np.asarray(samples.normals), descriptors), settings.template_points)
    observed_descriptors = np.zeros((CAMERA.height, CAMERA.width, 3))
    observed_descriptors[out.instance_id == 1] = (out.object_coords_m[out.instance_id == 1] - low) / (high - low)
    observation = observe(CAMERA, out.depth_m, out.instance_id == 1, observed_descriptors, settings)
    T_true = invert_transform(T_world_camera) @ T_world_object
    return template, T_true, observation, DepthView(CAMERA, out.depth_m), settings


def _errors(T: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    return rotation_angle_deg(T[:3, :3], T_true[:3, :3]), float(np.linalg.norm(T[:3, 3] - T_true[:3, 3]))


@pytest.mark.parametrize("screen_iterations, kept", [(0, 8), (3, 8), (3, 3)])
@pytest.mark.parametrize("turns", ["rotation_group", "length_axis"])
@pytest.mark.parametrize("turn", range(1, 8))
def test_a_shoe_rolled_or_turned_end_for_end_is_turned_back(standing_shoe, turn, turns, screen_iterations, kept):
    """Each of the 7 turns that keep the shoe's length on its line (quarter and half turns about it,
    half-turns end for end), by either turn set that holds them, every turn refined in full, or
    screened first down to 8 (the rotation group's 23; the length axis's 7 are fewer) or to 3 (the
    demo's)."""
    template, T_true, observation, view, settings = standing_shoe
    assert settings.turn_check.turns == "rotation_group" and settings.refine.enabled
    T_turned = T_true @ principal_turns(template.points_m, "length_axis")[turn]
    assert _errors(T_turned, T_true)[0] > 85
    turn_check = dataclasses.replace(settings.turn_check, turns=turns, screen_iterations=screen_iterations, kept=kept)
    settings = dataclasses.replace(settings, turn_check=turn_check)
    T, _ = check_turns(
        template.points_m,
        template.normals,
        template.descriptors,
        template.centre_m,
        observation,
        view,
        T_turned,
        1.0,
        settings,
    )
    degrees, metres = _errors(T, T_true)
    assert degrees < 5.0 and metres < 0.01, (degrees, metres)


def test_screening_refines_every_turn_briefly_and_the_best_in_full(standing_shoe, monkeypatch):
    template, T_true, observation, view, settings = standing_shoe
    calls, original = [], turn_check.refine

    def counted(*args):
        poses, cfg = args[-2], args[-1]
        calls.append((len(poses), cfg.refine.iterations))
        return original(*args)

    monkeypatch.setattr(turn_check, "refine", counted)
    T_turned = T_true @ principal_turns(template.points_m, "length_axis")[4]
    screening = dataclasses.replace(settings.turn_check, screen_iterations=3, kept=5)
    screened = dataclasses.replace(settings, turn_check=screening)
    T, _ = check_turns(
        template.points_m,
        template.normals,
        template.descriptors,
        template.centre_m,
        observation,
        view,
        T_turned,
        1.0,
        screened,
    )
    assert calls == [(23, 3), (5, settings.refine.iterations)]
    degrees, metres = _errors(T, T_true)
    assert degrees < 5.0 and metres < 0.01, (degrees, metres)
    calls.clear()
    full = dataclasses.replace(settings, turn_check=dataclasses.replace(settings.turn_check, screen_iterations=0))
    check_turns(
        template.points_m,
        template.normals,
        template.descriptors,
        template.centre_m,
        observation,
        view,
        T_turned,
        1.0,
        full,
    )
    assert calls == [(23, settings.refine.iterations)]


def test_register_with_the_frame_turns_back_what_the_descriptors_turned_round(standing_shoe):
    """The descriptors put heel for toe: the global registration lands turned round by 180 deg,
    whatever its own search (none here); given the frame's depth, the turn check puts it back."""
    template, T_true, observation, view, settings = standing_shoe
    hypotheses = dataclasses.replace(settings.hypotheses, turns="none", iterations=0, kept=1)
    search = dataclasses.replace(settings, hypotheses=hypotheses)
    assert _errors(register("multilink", template, observation, search).T_camera_template, T_true)[0] > 150
    result = register("multilink", template, observation, search, view=view)
    degrees, metres = _errors(result.T_camera_template, T_true)
    assert result.status == "ok" and degrees < 5.0 and metres < 0.01, (degrees, metres)
    unchecked = dataclasses.replace(search, turn_check=dataclasses.replace(search.turn_check, turns="none"))
    T_unchecked = register("multilink", template, observation, unchecked, view=view).T_camera_template
    assert _errors(T_unchecked, T_true)[0] > 150
