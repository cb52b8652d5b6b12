"""Reading control pairs: values, roles, and errors that name the file, line and column."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from damwatch.errors import InputFileError
from damwatch.transform import read_pairs_csv, write_pairs_csv
from damwatch.transform.pairs import ControlPairs

GOOD = """name,lat,lon,h,X,Y,Z,role,note
G1,29.6,106.5,250.1,0.0,0.0,300.0,control,crest west
G2,29.6001,106.5002,250.2,19.3,11.1,300.1,check,
G3,29.6002,106.5001,250.3,9.9,22.2,300.2,,no role means control
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "pairs.csv"
    p.write_text(text, encoding="utf-8")
    return p


def test_reads_values_and_roles(tmp_path: Path) -> None:
    pairs = read_pairs_csv(_write(tmp_path, GOOD))
    assert pairs.name.tolist() == ["G1", "G2", "G3"]
    assert pairs.role.tolist() == ["control", "check", "control"]
    np.testing.assert_allclose(pairs.local_m[1], [19.3, 11.1, 300.1])
    assert pairs.lat_deg[2] == 29.6002


def test_round_trip_through_csv(tmp_path: Path) -> None:
    pairs = read_pairs_csv(_write(tmp_path, GOOD))
    out = tmp_path / "again.csv"
    write_pairs_csv(pairs, out)
    again = read_pairs_csv(out)
    np.testing.assert_allclose(again.local_m, pairs.local_m)
    np.testing.assert_allclose(again.lat_deg, pairs.lat_deg, atol=1e-10)
    assert again.role.tolist() == pairs.role.tolist()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "no control pairs: the file is empty"),
        ("name,lat,lon,h,X,Y\nG1,1,2,3,4,5\n", "line 1: the header .* lacks column.s. Z"),
        ("name,X,Y,Z\nG1,0,0,0\n", "line 1: the header .* lacks column.s. lat, lon, h"),
        ("name,lat,lon,h,X,Y,Z\nG1,29.6,106.5,abc,0,0,0\n", "line 2, column 'h': 'abc' is not a number"),
        ("name,lat,lon,h,X,Y,Z\nG1,29.6,106.5,1,0,0,0\nG2,29.6,106.5,nan,0,0,0\n", "line 3, column 'h'"),
        ("name,lat,lon,h,X,Y,Z\nG1,106.5,29.6,1,0,0,0\n", "line 2, column 'lat'.*swapped"),
        ("name,lat,lon,h,X,Y,Z,role\nG1,29.6,106.5,1,0,0,0,gcp\n", "line 2, column 'role'"),
        ("name,lat,lon,h,X,Y,Z\nG1,29.6,106.5\n", "line 2, column 'X': missing value"),
        ("name,lat,lon,h,X,Y,Z\nG1,29.6,106.5,,0,0,0\n", "line 2, column 'h': missing value"),
        (
            "name,lat,lon,h,X,Y,Z\nG1,29.6,106.5,1,0,0,0\nG1,29.6,106.5,1,5,0,0\n",
            "line 3.*already used on line 2",
        ),
    ],
)
def test_errors_name_line_and_column(tmp_path: Path, text: str, match: str) -> None:
    p = _write(tmp_path, text)
    with pytest.raises(InputFileError, match=match) as info:
        read_pairs_csv(p)
    assert str(p) in str(info.value)


def test_the_gcp_table_s_forms_are_read_too(tmp_path: Path) -> None:
    """One reader for every control-point table: other column names and orders, semicolons,
    comments — what a GCP file may hold — read as pairs."""
    p = _write(
        tmp_path,
        "# surveyed 2024-05-06\nGCP;x_local_m;y_local_m;z_local_m;latitude;longitude;height;role\n"
        "G1;0.0;0.0;300.0;29.6;106.5;250.1;\nG2;19.3;11.1;300.1;29.6001;106.5002;250.2;check\n",
    )
    pairs = read_pairs_csv(p)
    assert pairs.name.tolist() == ["G1", "G2"] and pairs.role.tolist() == ["control", "check"]
    np.testing.assert_allclose(pairs.local_m[1], [19.3, 11.1, 300.1])
    assert pairs.h_ellps_m[0] == 250.1


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match="no such file"):
        read_pairs_csv(tmp_path / "nope.csv")


def test_shape_checks() -> None:
    with pytest.raises(ValueError, match="local_m must have shape"):
        ControlPairs(
            np.array(["a"]), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros((2, 3)), np.array(["control"])
        )
