from __future__ import annotations

from pathlib import Path

import pytest

from amtlog.config import ClutchCurve, clutch_toml, load_bed, load_clutch
from amtlog.errors import ConfigError, ExitCode, InputNotFound


def test_sample_bed_loads(samples: Path) -> None:
    bed = load_bed(samples / "bed.toml")
    assert bed.ratios[1] == 14.28 and bed.efficiency[3] == 0.9
    assert bed.clutch.coefficients == (17.2431, 21.0131, 0.2839)
    assert bed.conveyor is not None and bed.limits.max_belt_accel_m_s2 == 0.3


def test_unknown_key_names_key_file_and_line(tmp_path: Path) -> None:
    p = tmp_path / "bed.toml"
    p.write_text('[transmission]\nratios = { "1" = 14.28 }\n\n[clutch]\nkiss_point = 10\n')
    with pytest.raises(ConfigError) as e:
        load_bed(p)
    assert (
        "kiss_point" in e.value.message and str(p) in e.value.message and ":5:" in e.value.message
    )
    assert e.value.exit_code == ExitCode.CONFIG


def test_invalid_toml_names_line(tmp_path: Path) -> None:
    p = tmp_path / "bed.toml"
    p.write_text("[sampling]\ndt_s = = 0.01\n")
    with pytest.raises(ConfigError) as e:
        load_bed(p)
    assert "line 2" in e.value.message


def test_unknown_channel_and_bad_unit(tmp_path: Path) -> None:
    p = tmp_path / "bed.toml"
    p.write_text('[channels.belt_speed]\ntopic = "/x"\n')
    with pytest.raises(ConfigError, match="belt_speed"):
        load_bed(p)
    p.write_text('[channels.output_speed]\nunit = "mm"\n')
    with pytest.raises(ConfigError, match="unit"):
        load_bed(p)


def test_missing_file() -> None:
    with pytest.raises(InputNotFound):
        load_bed("/nonexistent/bed.toml")


def test_clutch_file_round_trip(tmp_path: Path) -> None:
    c = ClutchCurve((17.0, 21.0, 0.3), 10.0, 0.25)
    p = tmp_path / "clutch.toml"
    p.write_text(clutch_toml(c))
    assert load_clutch(p) == c
