"""Global registration of the template to one occluded, cluttered instance: success and time per method.

The setup (the report's Table III, on synthetic data with ground truth): procedural shoe 1 (the
demo profile's shoe settings) is the template (``TEMPLATE_POINTS`` area-uniform surface samples with normals,
each with a noise-free descriptor). Each of ``TRIALS`` instances is the same shoe at a uniformly
random rotation, 0.6 m in front of the camera (+-5 cm): ``SURFACE_SAMPLES`` surface samples, only
those the camera sees (Open3D hidden-point removal), 40 % more cut away by a random half-space
through their centroid (heavy occlusion), 2 mm Gaussian noise; then 30 % of the points are clutter,
uniform in the box 5 cm around the shoe's points with uniformly random descriptors. A descriptor
is the point's object-frame position normalised to [0, 1] over the shoe's bounding box (what a
perfectly learnt class-consistent DON would give; the renderer's "oracle" descriptors), plus
0.03 Gaussian noise on the observation. Observations are built with :func:`observation_from_points`
(the oracle's registration settings' voxel and outlier settings), the template subsampled once with
:func:`subsample_template`; neither is in the registration time.

A second set, ``cross_instance``, registers the same template to other shoes of the class (procedural
shoes 2 to 6, each with descriptors normalised over its own box), as the pipeline must.

Methods: feature ICP and multi-link, each without and with refinement (``shoepose.pose.register``,
no initial pose), and peers: Open3D's RANSAC on descriptor correspondences
(``registration_ransac_based_on_feature_matching``, the descriptors as ``Feature``) followed by our
point-to-plane refinement; probreg's FilterReg when probreg is importable (it is not a dependency).
Success: rotation error < 10 deg and translation error < 2 cm. Time: each registration runs
``REPEATS`` times and keeps its fastest (the benchmark shares the CPU with other jobs); the table
gives the median over trials, in ms; the methods take turns on each instance. The ablations change
one multi-link setting at a time; ``harder`` repeats the hypothesis ablations with 60 % cut away and
50 % clutter.
Run: ``.venv/bin/python benchmarks/bench_registration.py`` (or ``make bench``).
"""

from __future__ import annotations

import time

import numpy as np
import open3d as o3d
from common import with_changes, write_result

from shoepose.config import RegistrationConfig, compose
from shoepose.geometry.transforms import make_transform, quaternion_to_matrix, rotation_angle_deg, transform_points
from shoepose.pose.observation import Observation, observation_from_points
from shoepose.pose.refine import point_to_plane_icp
from shoepose.pose.registration import Template, register, subsample_template
from shoepose.synth.shoes import generate_shoe

TRIALS = 30
REPEATS = 3
TEMPLATE_POINTS = 2000
SURFACE_SAMPLES = 6000
CROP_FRACTION = 0.4
HARD_CROP_FRACTION, HARD_OUTLIER_FRACTION = 0.6, 0.5
NOISE_M = 0.002
DESCRIPTOR_NOISE = 0.03
OUTLIER_FRACTION = 0.3
CLUTTER_MARGIN_M = 0.05
SUCCESS_DEG, SUCCESS_M = 10.0, 0.02
RANSAC_ITERATIONS, RANSAC_CONFIDENCE = 100_000, 0.999


def shoe_surface(seed: int) -> o3d.geometry.TriangleMesh:
    """The demo profile's procedural shoe ``seed`` as an Open3D mesh in its object frame."""
    shoe = generate_shoe(seed, compose(["profile=demo"]).objects.procedural)
    vertices, triangles = o3d.utility.Vector3dVector(shoe.vertices_m), o3d.utility.Vector3iVector(shoe.triangles)
    mesh = o3d.geometry.TriangleMesh(vertices, triangles)
    mesh.compute_triangle_normals()
    return mesh


def surface_samples(
    mesh: o3d.geometry.TriangleMesh, count: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``count`` area-uniform samples of ``mesh``: points (count, 3), normals (count, 3) and
    descriptors (count, 3), the points normalised to [0, 1] over the mesh's bounding box."""
    o3d.utility.random.seed(seed)
    cloud = mesh.sample_points_uniformly(count, use_triangle_normal=True)
    points = np.asarray(cloud.points)
    low, high = mesh.get_min_bound(), mesh.get_max_bound()
    return points, np.asarray(cloud.normals), (points - low) / (high - low)


def random_instance(
    mesh: o3d.geometry.TriangleMesh, rng: np.random.Generator, crop_fraction: float, outlier_fraction: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One occluded, noisy, cluttered instance (module docstring), ``crop_fraction`` of its seen
    points cut away and ``outlier_fraction`` of the result clutter: camera-frame points (N, 3),
    descriptors (N, 3) and the true ``T_camera_template`` (4, 4)."""
    points_object, _, descriptors = surface_samples(mesh, SURFACE_SAMPLES, int(rng.integers(2**31)))
    R = quaternion_to_matrix(rng.normal(size=4))
    T_camera_object = make_transform(R, np.array([0.0, 0.0, 0.6]) + rng.uniform(-0.05, 0.05, 3))
    points = transform_points(T_camera_object, points_object)
    _, seen = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)).hidden_point_removal(np.zeros(3), 100.0)
    points, descriptors = points[seen], descriptors[seen]
    direction = rng.normal(size=3)
    offsets = (points - points.mean(axis=0)) @ direction
    kept = offsets > np.quantile(offsets, crop_fraction)
    points = points[kept] + rng.normal(scale=NOISE_M, size=(int(kept.sum()), 3))
    descriptors = descriptors[kept] + rng.normal(scale=DESCRIPTOR_NOISE, size=(int(kept.sum()), 3))
    clutter = round(outlier_fraction / (1.0 - outlier_fraction) * len(points))
    low, high = points.min(axis=0) - CLUTTER_MARGIN_M, points.max(axis=0) + CLUTTER_MARGIN_M
    points = np.vstack([points, rng.uniform(low, high, (clutter, 3))])
    descriptors = np.vstack([descriptors, rng.random((clutter, 3))])
    return points, descriptors, T_camera_object


def errors(T_estimate: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Rotation error (deg) and translation error (m) of a pose; inf for a NaN pose."""
    if not np.isfinite(T_estimate).all():
        return np.inf, np.inf
    degrees = rotation_angle_deg(T_estimate[:3, :3], T_true[:3, :3])
    return degrees, float(np.linalg.norm(T_estimate[:3, 3] - T_true[:3, 3]))


def ransac_then_refine(template: Template, observation: Observation, cfg: RegistrationConfig) -> np.ndarray:
    """Open3D RANSAC on mutual-free descriptor correspondences (edge-length and distance checks),
    then :func:`point_to_plane_icp` (the ``icp`` refinement): ``T_camera_template`` (4, 4)."""
    registration = o3d.pipelines.registration
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(template.points_m))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(observation.points_camera_m))
    features = []
    for descriptors in (template.descriptors, observation.descriptors):
        feature = registration.Feature()
        feature.data = np.ascontiguousarray(descriptors.T)
        features.append(feature)
    result = registration.registration_ransac_based_on_feature_matching(
        source, target, features[0], features[1], False, cfg.score.inlier_distance_m,
        registration.TransformationEstimationPointToPoint(False), 3,
        [registration.CorrespondenceCheckerBasedOnEdgeLength(0.9),
         registration.CorrespondenceCheckerBasedOnDistance(cfg.score.inlier_distance_m)],
        registration.RANSACConvergenceCriteria(RANSAC_ITERATIONS, RANSAC_CONFIDENCE),
    )  # fmt: skip
    return point_to_plane_icp(
        template.points_m, template.normals, observation.points_camera_m, observation.normals_camera,
        result.transformation, cfg.refine.max_distance_m, cfg.refine.iterations, cfg.cull_back_faces,
    )  # fmt: skip


def probreg_filterreg(template: Template, observation: Observation, cfg: RegistrationConfig) -> np.ndarray:
    """probreg's FilterReg (geometry only, its defaults, sigma^2 from ``multilink.sigma_init_m``):
    ``T_camera_template``."""
    from probreg import filterreg

    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(template.points_m))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(observation.points_camera_m))
    result = filterreg.registration_filterreg(source, target, sigma2=cfg.multilink.sigma_init_m**2)
    return make_transform(result.transformation.rot, result.transformation.t)


def timed(function) -> tuple[np.ndarray, float]:
    """``function()``'s pose and its fastest wall time over ``REPEATS`` runs, seconds."""
    best = np.inf
    for _ in range(REPEATS):
        start = time.perf_counter()
        T = function()
        best = min(best, time.perf_counter() - start)
    return T, best


def methods(template: Template, cfg: RegistrationConfig) -> dict:
    """{name: function(observation) -> pose}: ours (via ``register``) and the peers available."""
    table = {}
    for method in ("feature_icp", "multilink"):
        for with_refine in (False, True):
            variant = with_changes(cfg, {"refine.enabled": with_refine})
            table[method + ("+refine" if with_refine else "")] = lambda observation, m=method, c=variant: (
                register(m, template, observation, c).T_camera_template
            )
    table["open3d_ransac+refine"] = lambda observation: ransac_then_refine(template, observation, cfg)
    try:
        import probreg  # noqa: F401

        table["probreg_filterreg"] = lambda observation: probreg_filterreg(template, observation, cfg)
    except ImportError:
        print("bench_registration: probreg is not installed (make bench installs it); its row is left out")
    return table


def evaluate(functions: dict, instances: list[tuple[Observation, np.ndarray]]) -> list[dict]:
    """Successes, median time and median errors of each of ``functions`` ({name: observation -> pose})
    over ``instances``; the methods take turns on each instance, so load from other jobs hits all alike."""
    results = {name: [] for name in functions}
    for observation, T_true in instances:
        for name, function in functions.items():
            T, seconds = timed(lambda function=function, observation=observation: function(observation))
            results[name].append((*errors(T, T_true), 1000 * seconds))
    rows = []
    for name, values in results.items():
        degrees, metres, ms = np.array(values).T
        successes = int(np.sum((degrees < SUCCESS_DEG) & (metres < SUCCESS_M)))
        row = {
            "method": name, "success": f"{successes}/{len(instances)}",
            "rotation_success": f"{int(np.sum(degrees < SUCCESS_DEG))}/{len(instances)}",
            "median_ms": round(float(np.median(ms)), 2), "median_rotation_deg": round(float(np.median(degrees)), 2),
            "median_translation_mm": round(1000 * float(np.median(metres)), 1),
        }  # fmt: skip
        print(f"{name:36s} {row['success']:>6s} (rotation {row['rotation_success']:>6s}) {row['median_ms']:7.2f} ms  "
              f"median error {row['median_rotation_deg']:.2f} deg {row['median_translation_mm']:.1f} mm",
              flush=True)  # fmt: skip
        rows.append(row)
    return rows


def observe(points: np.ndarray, descriptors: np.ndarray, cfg: RegistrationConfig) -> Observation:
    settings = cfg.observation
    return observation_from_points(
        points, descriptors, settings.voxel_size_m, settings.outlier_neighbours, settings.outlier_std_ratio,
        settings.normal_neighbours, settings.min_points,
    )  # fmt: skip


def instances_of(
    meshes: list[o3d.geometry.TriangleMesh], cfg: RegistrationConfig, rng: np.random.Generator,
    crop_fraction: float = CROP_FRACTION, outlier_fraction: float = OUTLIER_FRACTION,
) -> tuple[list, float]:  # fmt: skip
    """``TRIALS`` observed instances, drawn in turn from ``meshes``, and the median ms to build one."""
    instances, build_ms = [], []
    for trial in range(TRIALS):
        points, descriptors, T_true = random_instance(meshes[trial % len(meshes)], rng, crop_fraction, outlier_fraction)
        start = time.perf_counter()
        instances.append((observe(points, descriptors, cfg), T_true))
        build_ms.append(1000 * (time.perf_counter() - start))
    return instances, float(np.median(build_ms))


ABLATIONS = {
    "hypotheses.minimal_sets=0": {"hypotheses.minimal_sets": 0},
    "hypotheses.minimal_sets=0, multilink.sigma_init_m=0.02": {
        "hypotheses.minimal_sets": 0,
        "multilink.sigma_init_m": 0.02,
    },
    "hypotheses.iterations=2": {"hypotheses.iterations": 2},
    "multilink.kernel_truncation_std=3.5": {"multilink.kernel_truncation_std": 3.5},
    "template_points=300": {"template_points": 300},
    "multilink.point_to_plane=false": {"multilink.point_to_plane": False},
    "multilink.point_to_point_weight=0": {"multilink.point_to_point_weight": 0.0},
    "cull_back_faces=false": {"cull_back_faces": False},
}


def main() -> None:
    cfg = compose(["profile=demo"]).registration.oracle  # the descriptors here have the oracle's scale
    rng = np.random.default_rng(0)
    mesh = shoe_surface(1)
    full = Template(*surface_samples(mesh, TEMPLATE_POINTS, 0))
    start = time.perf_counter()
    template = subsample_template(full, cfg.template_points)
    subsample_ms = 1000 * (time.perf_counter() - start)
    same, build_ms = instances_of([mesh], cfg, rng)
    sizes = [len(observation.points_camera_m) for observation, _ in same]
    print(
        f"observation: median {np.median(sizes):.0f} points, {build_ms:.1f} ms to build; "
        f"template subsampled in {subsample_ms:.1f} ms"
    )
    table = methods(template, cfg)
    print("== same shoe")
    rows = evaluate(table, same)
    print("== multi-link ablations (same shoe, without refinement), one setting changed at a time")
    ablations = {"default": table["multilink"]}
    for label, change in ABLATIONS.items():
        variant = with_changes(cfg, {"refine.enabled": False, **change})
        templates = subsample_template(full, variant.template_points)
        ablations[label] = lambda o, c=variant, t=templates: register("multilink", t, o, c).T_camera_template
    ablation_rows = evaluate(ablations, same)
    print(f"== harder: {HARD_CROP_FRACTION:.0%} cut away, {HARD_OUTLIER_FRACTION:.0%} clutter")
    hard, _ = instances_of([mesh], cfg, rng, HARD_CROP_FRACTION, HARD_OUTLIER_FRACTION)
    hard_names = (
        "default",
        "hypotheses.minimal_sets=0",
        "hypotheses.minimal_sets=0, multilink.sigma_init_m=0.02",
        "hypotheses.iterations=2",
    )
    peers = {name: table[name] for name in ("multilink+refine", "open3d_ransac+refine")}
    hard_rows = evaluate(peers | {name: ablations[name] for name in hard_names}, hard)
    print("== other shoes of the class (translation error includes their size difference)")
    others, _ = instances_of([shoe_surface(seed) for seed in range(2, 7)], cfg, rng)
    cross_names = ("feature_icp+refine", "multilink", "multilink+refine", "open3d_ransac+refine")
    cross = evaluate({name: table[name] for name in cross_names}, others)
    print("wrote", write_result("registration", {
        "setup": {"trials": TRIALS, "repeats": REPEATS, "template_points": cfg.template_points,
                  "template_subsample_ms": round(subsample_ms, 2),
                  "observation_points_median": int(np.median(sizes)), "observation_build_ms": round(build_ms, 2),
                  "crop_fraction": CROP_FRACTION, "noise_m": NOISE_M, "descriptor_noise": DESCRIPTOR_NOISE,
                  "outlier_fraction": OUTLIER_FRACTION, "probreg": "probreg_filterreg" in table},
        "rows": rows, "ablations": ablation_rows, "harder": hard_rows, "cross_instance": cross,
    }))  # fmt: skip


if __name__ == "__main__":
    main()
