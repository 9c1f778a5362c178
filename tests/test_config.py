"""The composed config: profiles, overrides and the errors for bad values."""

import pytest

from shoepose.config import compose, read_config, to_yaml
from shoepose.errors import ConfigError, DataFileError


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
    ],
)
def test_bad_values_name_key_value_and_expectation(override, message):
    with pytest.raises(ConfigError, match=message):
        compose(["profile=ci", override])


def test_read_config_round_trip_and_unknown_key(tmp_path):
    config = compose(["profile=ci"])
    path = tmp_path / "config.yaml"
    path.write_text(to_yaml(config))
    assert read_config(path) == config
    path.write_text(to_yaml(config).replace("render:\n  camera:\n", "render:\n  camera:\n    focal: 3\n", 1))
    with pytest.raises(DataFileError, match=r"render\.camera\.focal"):
        read_config(path)
