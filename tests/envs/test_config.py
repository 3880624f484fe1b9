"""Config precedence (kwargs > environment variables > file > defaults) and key checking."""

from __future__ import annotations

from pathlib import Path

import pytest

from amigo_env.config import EnvConfig, read_config_file, resolve_config
from amigo_env.errors import ConfigError


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "amigo.toml"
    path.write_text(text)
    return path


def test_defaults_without_file_or_variables() -> None:
    assert resolve_config(environ={}) == EnvConfig()


def test_precedence_kwargs_over_variables_over_file(tmp_path: Path) -> None:
    path = write(tmp_path, 'backend = "aria"\nport = "tcp://10.0.0.1:8101"\nworld = "box"\n')
    from_file = resolve_config(config_file=path, environ={})
    assert (from_file.backend, from_file.port, from_file.world) == (
        "aria",
        "tcp://10.0.0.1:8101",
        "box",
    )
    environ = {"AMIGO_PORT": "tcp://10.0.0.2:8101", "AMIGO_WORLD": "room2"}
    from_env = resolve_config(config_file=path, environ=environ)
    assert (from_env.backend, from_env.port, from_env.world) == (
        "aria",
        "tcp://10.0.0.2:8101",
        "room2",
    )
    explicit = resolve_config({"world": "room1", "port": None}, config_file=path, environ=environ)
    assert (explicit.port, explicit.world) == ("tcp://10.0.0.2:8101", "room1")


def test_config_file_from_variable(tmp_path: Path) -> None:
    path = write(tmp_path, "control_period = 3\n[backend_options]\nodometry = 'none'\n")
    config = resolve_config(environ={"AMIGO_CONFIG": str(path)})
    assert config.control_period == 3
    assert config.backend_options == {"odometry": "none"}
    merged = resolve_config(
        {"backend_options": {"physics_hz": 100.0}}, environ={"AMIGO_CONFIG": str(path)}
    )
    assert merged.backend_options == {"odometry": "none", "physics_hz": 100.0}


def test_variables_are_converted_to_the_key_type() -> None:
    config = resolve_config(
        environ={"AMIGO_CONTROL_PERIOD": "2", "AMIGO_PHYSICS_HZ": "100", "AMIGO_RANDOM_START": "no"}
    )
    assert (config.control_period, config.physics_hz, config.random_start) == (2, 100.0, False)


def test_unknown_file_key_is_named(tmp_path: Path) -> None:
    path = write(tmp_path, 'backend = "sim"\nwrold = "room2"\n')
    with pytest.raises(ConfigError, match="'wrold'"):
        read_config_file(path)


def test_unknown_argument_key_is_named() -> None:
    with pytest.raises(ConfigError, match="'speed'"):
        resolve_config({"speed": 3}, environ={})


@pytest.mark.parametrize(
    ("environ", "match"),
    [
        ({"AMIGO_CONTROL_PERIOD": "fast"}, "AMIGO_CONTROL_PERIOD"),
        ({"AMIGO_CONTROL_PERIOD": "0"}, "control_period"),
        ({"AMIGO_PHYSICS_HZ": "-5"}, "physics_hz"),
        ({"AMIGO_RANDOM_START": "maybe"}, "AMIGO_RANDOM_START"),
    ],
)
def test_bad_values_are_named(environ: dict[str, str], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        resolve_config(environ=environ)


def test_unreadable_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read config file"):
        resolve_config(config_file=tmp_path / "missing.toml", environ={})
    bad = write(tmp_path, "backend = \n")
    with pytest.raises(ConfigError, match="cannot read config file"):
        resolve_config(config_file=bad, environ={})
