"""The stage helpers that name a training run's resumable state."""

import shutil

from shoepose.stages import folder_fingerprint, settings_hash


def test_folder_fingerprint_follows_content_and_names(tmp_path):
    (tmp_path / "a" / "images").mkdir(parents=True)
    (tmp_path / "a" / "annotations.json").write_text('{"images": []}')
    (tmp_path / "a" / "images" / "000001.png").write_bytes(b"\x89PNG one")
    shutil.copytree(tmp_path / "a", tmp_path / "copy")
    (tmp_path / "copy" / ".snakemake_timestamp").write_text("")  # hidden files are not data
    assert folder_fingerprint(tmp_path / "copy") == folder_fingerprint(tmp_path / "a")
    (tmp_path / "copy" / "images" / "000001.png").write_bytes(b"\x89PNG two")
    assert folder_fingerprint(tmp_path / "copy") != folder_fingerprint(tmp_path / "a")
    shutil.copytree(tmp_path / "a", tmp_path / "renamed")
    (tmp_path / "renamed" / "images" / "000001.png").rename(tmp_path / "renamed" / "images" / "000002.png")
    assert folder_fingerprint(tmp_path / "renamed") != folder_fingerprint(tmp_path / "a")


def test_settings_hash_ignores_only_the_free_keys():
    settings = {"iterations": 10, "log_every": 1, "data": "abc"}
    assert settings_hash(settings, ("log_every",)) == settings_hash(settings | {"log_every": 5}, ("log_every",))
    assert settings_hash(settings, ("log_every",)) != settings_hash(settings | {"data": "abd"}, ("log_every",))
