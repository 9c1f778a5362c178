"""The composed config: profiles, overrides and the errors for bad values."""

import dataclasses
import json
from pathlib import Path

import pytest
import yaml

from shoepose.config import PROFILES, compose, read_config, to_yaml
from shoepose.errors import ConfigError, DataFileError
from shoepose.pose.pipeline import registration_for_source

# Per profile and descriptor source, every registration setting as it was before its settings were
# grouped (each source's flat settings, registration.don's applied for DON's).
FLAT_REGISTRATION = Path(__file__).parent / "data" / "registration_before_reshape.json"
# Each of those flat settings and where it is now, in registration.<source>.
FLAT_TO_NESTED = {
    "template_points": "template_points",
    "cull_back_faces": "cull_back_faces",
    "tolerance": "tolerance",
    "feature_icp_iterations": "feature_icp_iterations",
    "extra_templates": "extra_templates",
    "duplicate_distance_m": "duplicate_distance_m",
    "seed": "seed",
    "voxel_size_m": "observation.voxel_size_m",
    "outlier_neighbours": "observation.outlier_neighbours",
    "outlier_std_ratio": "observation.outlier_std_ratio",
    "normal_neighbours": "observation.normal_neighbours",
    "min_points": "observation.min_points",
    "support_plane_distance_m": "observation.support_plane_distance_m",
    "support_plane_min_fraction": "observation.support_plane_min_fraction",
    "foreground_distance_m": "observation.foreground_distance_m",
    "inlier_distance_m": "score.inlier_distance_m",
    "free_space_margin_m": "score.free_space_margin_m",
    "score_free_space_weight": "score.free_space_weight",
    "multilink_iterations": "multilink.iterations",
    "sigma_descriptor": "multilink.sigma_descriptor",
    "sigma_init_m": "multilink.sigma_init_m",
    "sigma_min_m": "multilink.sigma_min_m",
    "outlier_weight": "multilink.outlier_weight",
    "kernel_truncation_std": "multilink.kernel_truncation_std",
    "point_to_plane": "multilink.point_to_plane",
    "point_to_point_weight": "multilink.point_to_point_weight",
    "scale_min": "multilink.scale_min",
    "scale_max": "multilink.scale_max",
    "hypotheses": "hypotheses.minimal_sets",
    "hypothesis_turns": "hypotheses.turns",
    "hypothesis_iterations": "hypotheses.iterations",
    "hypothesis_score": "hypotheses.score",
    "hypotheses_kept": "hypotheses.kept",
    "hypothesis_voxel_size_m": "hypotheses.voxel_size_m",
    "refine": "refine.enabled",
    "refine_method": "refine.method",
    "refine_max_distance_m": "refine.max_distance_m",
    "refine_sigma_init_m": "refine.sigma_init_m",
    "refine_iterations": "refine.iterations",
    "turn_check": "turn_check.turns",
    "turn_check_screen_iterations": "turn_check.screen_iterations",
    "turn_check_kept": "turn_check.kept",
    "free_space_weight": "turn_check.free_space_weight",
    "agreement_weight": "turn_check.agreement_weight",
    "mask_rest_rounds": "mask_rest.rounds",
    "mask_rest_distance_m": "mask_rest.distance_m",
    "mask_rest_min_fraction": "mask_rest.min_fraction",
}


def test_profiles_compose():
    for profile in ("ci", "demo", "paper"):
        cfg = compose([f"profile={profile}"])
        assert cfg.profile_name == profile
        assert cfg.results_dir == f"results/{profile}"
    assert compose(["profile=paper"]).render.camera.width == 640
    assert compose([]).profile_name == "demo"


def test_override_reaches_the_typed_config():
    cfg = compose(["profile=ci", "render_single.num_scenes=5", "results_root=/tmp/x"])
    assert cfg.render_single.num_scenes == 5
    assert cfg.results_dir == "/tmp/x/ci"


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("render.camera.widht=200", r"render\.camera\.widht"),
        ("render.camera.width=abc", r"render\.camera\.width"),
        ("render.camera.width=4", r"render\.camera\.width = 4: expected a value >= 16 and <= 4096"),
        ("render.lighting.ambient_range=[0.6,0.2]", r"render\.lighting\.ambient_range .*low <= high"),
        ("render.lighting.ambient_range=[0.1]", r"render\.lighting\.ambient_range .*\[low, high\] pair"),
        ("objects.source=magic", r"objects\.source = 'magic': expected one of procedural, mesh_dir"),
        ("render.sensor.edge_dropout_prob=1.5", r"render\.sensor\.edge_dropout_prob = 1\.5"),
        ("profile=nonsense", r"profile"),
        ("registration.don.turn_check.turn=none", r"registration\.don\.turn_check\.turn\b"),
        ("registration.don.mask_rest.rounds=two", r"registration\.don\.mask_rest\.rounds"),
        ("registration.oracle.score.inlier_distance_m=2", r"registration\.oracle\.score\.inlier_distance_m = 2\.0"),
        ("registration.sigma_descriptor=0.1", r"registration\.sigma_descriptor"),  # the flat layout's
        (
            "registration.oracle.observation.foreground_distance_m=0.3",
            r"registration\.oracle\.observation\.foreground_distance_m = 0\.3: expected 0",
        ),
    ],
)
def test_bad_values_name_key_value_and_expectation(override, message):
    with pytest.raises(ConfigError, match=message):
        compose(["profile=ci", override])


def test_the_foreground_gate_needs_the_coordinate_channels():
    assert compose(["profile=demo"]).registration.don.observation.foreground_distance_m > 0
    assert compose(["profile=paper"]).registration.don.observation.foreground_distance_m == 0  # DON's own network
    with pytest.raises(
        ConfigError, match=r"registration\.don\.observation\.foreground_distance_m = 0\.25: .*object_coordinates"
    ):
        compose(["profile=ci", "descriptors.object_coordinates=false"])


def test_read_config_round_trip_and_unknown_key(tmp_path):
    config = compose(["profile=ci"])
    path = tmp_path / "config.yaml"
    path.write_text(to_yaml(config))
    assert read_config(path) == config
    path.write_text(to_yaml(config).replace("render:\n  camera:\n", "render:\n  camera:\n    focal: 3\n", 1))
    with pytest.raises(DataFileError, match=r"render\.camera\.focal"):
        read_config(path)


def _leaves(tree: dict, prefix: str = "") -> dict:
    """A nested dict's leaves by dotted key."""
    out = {}
    for key, value in tree.items():
        out.update(_leaves(value, f"{prefix}{key}.") if isinstance(value, dict) else {f"{prefix}{key}": value})
    return out


def test_registration_settings_are_the_flat_ones_grouped():
    """For every profile and descriptor source, each setting of the flat layout has the same value
    where it is now, and the grouped settings are those and no more."""
    before = json.loads(FLAT_REGISTRATION.read_text())
    assert sorted(before) == sorted(PROFILES)
    for profile in PROFILES:
        registration = compose([f"profile={profile}"]).registration
        assert sorted(before[profile]) == ["don", "oracle"]
        for source, flat in before[profile].items():
            assert sorted(flat) == sorted(FLAT_TO_NESTED)
            nested = _leaves(dataclasses.asdict(registration_for_source(registration, source)))
            assert sorted(nested) == sorted(FLAT_TO_NESTED.values())
            for old, new in FLAT_TO_NESTED.items():
                assert nested[new] == flat[old] and type(nested[new]) is type(flat[old]), (profile, source, old)


def test_one_source_registration_setting_overridden():
    default = compose(["profile=ci"]).registration
    registration = compose(["profile=ci", "registration.don.turn_check.turns=rotation_group"]).registration
    assert registration.don.turn_check.turns == "rotation_group" != default.don.turn_check.turns
    assert registration.oracle == default.oracle


def test_read_config_refuses_the_flat_registration_layout(tmp_path):
    """A results folder's config.yaml from before the registration settings were grouped per source."""
    config = yaml.safe_load(to_yaml(compose(["profile=ci"])))
    flat = json.loads(FLAT_REGISTRATION.read_text())["ci"]
    config["registration"] = flat["oracle"] | {"don": {"sigma_descriptor": flat["don"]["sigma_descriptor"]}}
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(config))
    with pytest.raises(DataFileError, match=rf"{path}.*registration\.agreement_weight"):
        read_config(path)
