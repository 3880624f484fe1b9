"""Robot descriptions: the values of ARIA's parameter files and custom model files."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from amigo_env.errors import ConfigError, UnknownModelError
from amigo_env.models import AMIGO, AMIGO_SH, P3DX_SH, get_model, load_model


def test_amigo_sh_matches_arias_parameter_file() -> None:
    assert AMIGO_SH.sonar_count == 8
    assert [(s.x, s.y, s.th) for s in AMIGO_SH.sonars][1] == (125, 75, 41)
    assert AMIGO_SH.sonars[4].x == 120  # amigo-sh.p is slightly asymmetric
    assert AMIGO_SH.diff_conv == pytest.approx(0.011)
    assert AMIGO_SH.top_vel == 1000 and AMIGO_SH.top_rot_vel == 300
    assert AMIGO_SH.angle_conv == pytest.approx(0.001534, rel=1e-3)
    assert AMIGO_SH.encoder_ticks == 500
    assert AMIGO_SH.length == 330


def test_old_amigo_firmware_differs_only_in_protocol_units() -> None:
    assert AMIGO.dist_conv == 0.5083 and AMIGO.vel_conv == 0.6154
    assert AMIGO.sonars == AMIGO_SH.sonars and AMIGO.wheel_base == AMIGO_SH.wheel_base


def test_pioneer_has_sixteen_sonars() -> None:
    assert P3DX_SH.sonar_count == 16
    assert P3DX_SH.diff_conv == pytest.approx(0.0056)
    assert P3DX_SH.sonar_array().shape == (16, 3)


def test_ticks_per_mm_follow_the_encoder_and_wheel() -> None:
    expected = 500 * AMIGO_SH.gear_ratio / (math.pi * AMIGO_SH.wheel_diameter)
    assert AMIGO_SH.ticks_per_mm == pytest.approx(expected)


def test_get_model_by_name_is_case_insensitive() -> None:
    assert get_model("AMIGO-SH") is AMIGO_SH
    assert get_model(P3DX_SH) is P3DX_SH
    with pytest.raises(UnknownModelError, match="p3dx-sh"):
        get_model("pioneer")


def test_a_custom_model_file_overrides_a_base(tmp_path: Path) -> None:
    path = tmp_path / "slow.toml"
    path.write_text('base = "amigo-sh"\nname = "amigo-slow"\nvel_max = 300.0\n')
    model = load_model(path)
    assert model.name == "amigo-slow" and model.vel_max == 300.0
    assert model.sonars == AMIGO_SH.sonars
    assert get_model(path).vel_max == 300.0


def test_a_custom_model_with_its_own_sonars(tmp_path: Path) -> None:
    path = tmp_path / "ring.toml"
    path.write_text('name = "ring"\nsonars = [[100, 0, 0], [0, 100, 90], [-100, 0, 180]]\n')
    assert load_model(path).sonar_count == 3


def test_bad_model_files_name_the_problem(tmp_path: Path) -> None:
    unknown = tmp_path / "typo.toml"
    unknown.write_text("vel_maximum = 300\n")
    with pytest.raises(ConfigError, match="vel_maximum"):
        load_model(unknown)
    broken = tmp_path / "broken.toml"
    broken.write_text("vel_max = = 3\n")
    with pytest.raises(ConfigError, match=r"broken\.toml"):
        load_model(broken)
    with pytest.raises(ConfigError, match=r"missing\.toml"):
        load_model(tmp_path / "missing.toml")
