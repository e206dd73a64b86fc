"""Config files: YAML round trip and one clear error per malformed file."""

from __future__ import annotations

import dataclasses

import pytest

from fusion_slam.config import ConfigError, SlamConfig
from fusion_slam.config._base import load_yaml, save_yaml


def test_yaml_round_trip(tmp_path) -> None:
    base = SlamConfig()
    config = dataclasses.replace(
        base, frontend=dataclasses.replace(base.frontend, sequence_length=5, theta_fusion=0.7)
    )
    save_yaml(config, tmp_path / "config.yaml")
    assert load_yaml(SlamConfig, tmp_path / "config.yaml") == config


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (": : :\n", r"is not valid YAML at line 1, column 1: expected <block end>"),
        ("frontend:\n  top_k: [1\n", r"is not valid YAML at line 3, column 1"),
        ("- a\n- b\n", "must hold a mapping"),
        ("frontend:\n  frobnicate: 1\n", "unknown setting 'bad.frontend.frobnicate'"),
    ],
)
def test_malformed_file_is_one_clear_error(tmp_path, text: str, message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_yaml(SlamConfig, path)
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path) -> None:
    with pytest.raises(ConfigError, match="config file not found"):
        load_yaml(SlamConfig, tmp_path / "nope.yaml")
