"""The electronic fence: zones, error ellipses, alerts, dwell records, hotspots, GeoJSON."""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np
import pandas as pd
import pytest
import shapely
from scipy.stats import chi2

from damwatch.damconfig import FenceZone
from damwatch.errors import ConfigError
from damwatch.fence.alerts import ALERT_COLUMNS, fence_alerts
from damwatch.fence.dwell import DWELL_COLUMNS, HOTSPOT_COLUMNS, dwell_records, hotspot_grid
from damwatch.fence.geojson import CRS_NOTE, cells_geojson, json_safe, points_geojson, write_geojson
from damwatch.fence.zones import (
    Fence,
    FenceInputError,
    confidence_scale,
    ellipse_polygon,
    error_ellipse,
    error_ellipses,
)

K95 = 2.4477  # sqrt(chi2.ppf(0.95, 2))
EPOCHS = ("2024-05-06", "2024-05-13", "2024-05-20")


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def fence() -> Fence:
    """Crest road (allowed) between the upstream alarm and downstream warn slopes, plus a
    height-banded spillway channel (alarm, 0–10 m) overlapping the downstream slope."""
    zones = [
        FenceZone(name="crest road", rule="allowed", polygon=[(-40, -3), (40, -3), (40, 3), (-40, 3)]),
        FenceZone(
            name="upstream slope",
            rule="alarm",
            polygon=[(-40, -40), (40, -40), (40, -3), (-40, -3), (-40, -40)],  # closed ring
        ),
        FenceZone(name="downstream slope", rule="warn", polygon=[(-40, 3), (40, 3), (40, 40), (-40, 40)]),
        FenceZone(
            name="spillway channel",
            rule="alarm",
            polygon=[(30, 5), (40, 5), (40, 20), (30, 20)],
            z_min_m=0.0,
            z_max_m=10.0,
        ),
    ]
    return Fence.from_zones(zones)


def make_targets(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """A targets table; each row gives X, Y and any field that differs from the defaults.

    ``sigma`` (planar standard deviation, m) sets cov_xx = cov_yy = sigma², cov_xy = 0.
    """
    records = []
    for i, row in enumerate(rows):
        sigma = row.pop("sigma", 0.05)
        rec = {
            "dam": "d1",
            "epoch": EPOCHS[0],
            "time": pd.Timestamp(f"{row.get('epoch', EPOCHS[0])} 09:00") + pd.Timedelta(seconds=10 * i),
            "image": f"DJI_{i:04d}_W.JPG",
            "target_id": f"DJI_{i:04d}_W.JPG#1",
            "kind": "person",
            "method": "footpoint",
            "Z": 5.0,
            "cov_xx": sigma**2,
            "cov_xy": 0.0,
            "cov_yy": sigma**2,
            "cov_zz": 0.0,
            "note": "extra column",
        }
        rec.update(row)
        records.append(rec)
    frame = pd.DataFrame(records)
    frame["time"] = frame["time"].astype("datetime64[ns]")
    return frame


def empty_targets() -> pd.DataFrame:
    return make_targets([{"X": 0.0, "Y": 0.0}]).iloc[0:0]


# --------------------------------------------------------------------------- zones


def test_zones_at_inside_outside_vertex_and_edge(fence: Fence) -> None:
    assert fence.zones_at(0.0, 0.0, 5.0) == ["crest road"]
    assert fence.zones_at(0.0, -10.0, 5.0) == ["upstream slope"]
    assert fence.zones_at(100.0, 0.0, 5.0) == []
    # A shared vertex and a shared edge count for both zones.
    assert fence.zones_at(-40.0, -3.0, 5.0) == ["crest road", "upstream slope"]
    assert fence.zones_at(0.0, 3.0, 5.0) == ["crest road", "downstream slope"]
    # Just beyond the outer vertex of the upstream slope: outside.
    assert fence.zones_at(-40.001, -40.001, 5.0) == []


def test_height_band_limits_a_zone(fence: Fence) -> None:
    assert fence.zones_at(35.0, 10.0, 5.0) == ["downstream slope", "spillway channel"]
    assert fence.zones_at(35.0, 10.0, 10.0) == ["downstream slope", "spillway channel"]  # band edge
    assert fence.zones_at(35.0, 10.0, 10.5) == ["downstream slope"]
    assert fence.zones_at(35.0, 10.0, -0.5) == ["downstream slope"]
    # Unknown height: the band cannot rule the zone out.
    assert fence.zones_at(35.0, 10.0) == ["downstream slope", "spillway channel"]


def test_locate_takes_the_most_severe_rule(fence: Fence) -> None:
    pts = [
        [35.0, 10.0, 5.0],  # warn + alarm (band) -> alarm
        [35.0, 10.0, 15.0],  # above the band -> warn
        [0.0, 3.0, 5.0],  # allowed + warn edge -> warn
        [0.0, -3.0, 5.0],  # allowed + alarm edge -> alarm
        [0.0, 0.0, 5.0],  # allowed only
        [0.0, 100.0, 5.0],  # nowhere
        [35.0, 10.0, np.nan],  # unknown height -> alarm
    ]
    where = fence.locate(pts)
    assert list(where.rule) == ["alarm", "warn", "warn", "alarm", "allowed", "none", "alarm"]
    assert list(where.zone) == [
        "spillway channel",
        "downstream slope",
        "downstream slope",
        "upstream slope",
        "crest road",
        None,
        "spillway channel",
    ]


def test_locate_random_points_agree_with_zones_at(fence: Fence) -> None:
    rng = np.random.default_rng(7)
    pts = np.column_stack([rng.uniform(-50, 50, 200), rng.uniform(-50, 50, 200), rng.uniform(-5, 15, 200)])
    where = fence.locate(pts)
    severity = {"none": 0, "allowed": 1, "warn": 2, "alarm": 3}
    rules = {z.name: z.rule for z in fence.zones}
    for p, rule in zip(pts, where.rule, strict=True):
        names = fence.zones_at(*p)
        assert severity[rule] == max((severity[rules[n]] for n in names), default=0)


def test_locate_empty_and_bad_shapes(fence: Fence) -> None:
    where = fence.locate(np.zeros((0, 3)))
    assert where.zone.shape == (0,) and where.rule.shape == (0,)
    with pytest.raises(FenceInputError, match=r"shape \(n, 3\)"):
        fence.locate([[1.0, 2.0]])
    with pytest.raises(FenceInputError, match="no plan position"):
        fence.locate([[np.nan, 2.0, 0.0]])
    empty = Fence.from_zones([])
    assert list(empty.locate([[0.0, 0.0, 0.0]]).rule) == ["none"]


def test_duplicate_zone_names_are_refused() -> None:
    zone = FenceZone(name="slope", rule="warn", polygon=[(0, 0), (1, 0), (0, 1)])
    with pytest.raises(ConfigError, match="two zones are named 'slope'"):
        Fence.from_zones([zone, zone])


def test_closing_vertex_is_optional(fence: Fence) -> None:
    upstream = fence.zones[1]
    assert upstream.polygon.area == pytest.approx(80.0 * 37.0)
    assert len(upstream.polygon.exterior.coords) == 5  # four corners + shapely's closure


# --------------------------------------------------------------------------- ellipses


def test_confidence_scale() -> None:
    assert confidence_scale(0.95) == pytest.approx(K95, abs=1e-4)
    assert confidence_scale(0.95) == pytest.approx(math.sqrt(chi2.ppf(0.95, 2)))
    assert confidence_scale(1.0 - math.exp(-0.5)) == pytest.approx(1.0)  # the 1-sigma ellipse
    assert confidence_scale(0.95, dof=1) == pytest.approx(1.95996, abs=1e-4)
    for bad in (0.0, 1.0, 1.5, -0.1):
        with pytest.raises(ConfigError, match="confidence"):
            confidence_scale(bad)


def test_error_ellipse_axis_aligned() -> None:
    major, minor, azimuth = error_ellipse([[4.0, 0.0], [0.0, 1.0]])
    assert (major, minor, azimuth) == pytest.approx((2.0 * K95, 1.0 * K95, 90.0), abs=1e-3)
    major, minor, azimuth = error_ellipse([[1.0, 0.0], [0.0, 9.0]], confidence=1.0 - math.exp(-0.5))
    assert (major, minor, azimuth) == pytest.approx((3.0, 1.0, 0.0), abs=1e-9)


def test_error_ellipse_rotated() -> None:
    # Major axis σ = 3 m pointing at azimuth 30° (clockwise from +Y), minor σ = 1 m.
    az = math.radians(30.0)
    u = np.array([math.sin(az), math.cos(az)])
    v = np.array([math.cos(az), -math.sin(az)])
    cov = 9.0 * np.outer(u, u) + 1.0 * np.outer(v, v)
    e = error_ellipse(cov)
    assert e.semi_major_m == pytest.approx(3.0 * K95, abs=1e-3)
    assert e.semi_minor_m == pytest.approx(1.0 * K95, abs=1e-3)
    assert e.azimuth_deg == pytest.approx(30.0)
    # Azimuth 120°: the same axes reflected -> positive correlation flips sign.
    e2 = error_ellipse(cov * np.array([[1, -1], [-1, 1]]))
    assert e2.azimuth_deg == pytest.approx(150.0)


def test_error_ellipses_rebuild_their_covariance() -> None:
    rng = np.random.default_rng(11)
    a = rng.normal(size=(50, 2, 2))
    cov = a @ a.transpose(0, 2, 1)
    k = 1.7
    conf = float(chi2.cdf(k**2, 2))
    major, minor, azimuth = error_ellipses(cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1], conf)
    assert np.all(major >= minor) and np.all((azimuth >= 0) & (azimuth < 180))
    az = np.radians(azimuth)
    u = np.stack([np.sin(az), np.cos(az)], axis=1)
    v = np.stack([np.cos(az), -np.sin(az)], axis=1)
    rebuilt = ((major / k) ** 2)[:, None, None] * np.einsum("ni,nj->nij", u, u) + ((minor / k) ** 2)[
        :, None, None
    ] * np.einsum("ni,nj->nij", v, v)
    np.testing.assert_allclose(rebuilt, cov, atol=1e-9)


def test_error_ellipse_degenerate_and_invalid() -> None:
    assert error_ellipse(np.zeros((2, 2))) == (0.0, 0.0, 90.0)
    major, minor, _ = error_ellipse([[1.0, 1.0], [1.0, 1.0]])  # flat: rank 1
    assert major == pytest.approx(math.sqrt(2.0) * K95, abs=1e-3) and minor == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(FenceInputError, match="positive semi-definite"):
        error_ellipse([[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(FenceInputError, match="symmetric"):
        error_ellipse([[1.0, 0.1], [0.0, 1.0]])
    with pytest.raises(FenceInputError, match="finite 2×2"):
        error_ellipse([[np.nan, 0.0], [0.0, 1.0]])
    major, minor, azimuth = error_ellipses([np.nan], [0.0], [1.0])
    assert np.isnan(major[0]) and np.isnan(minor[0]) and np.isnan(azimuth[0])


def test_ellipse_polygon_circumscribes_the_ellipse() -> None:
    poly = ellipse_polygon(10.0, 20.0, 3.0, 1.0, 30.0)
    assert poly.is_valid and len(poly.exterior.coords) == 65
    assert poly.area == pytest.approx(math.pi * 3.0 * 1.0, rel=3e-3)
    assert poly.area >= math.pi * 3.0
    t = np.linspace(0, 2 * np.pi, 721)
    az = math.radians(30.0)
    ex = 10.0 + 3.0 * np.cos(t) * math.sin(az) + 1.0 * np.sin(t) * math.cos(az)
    ey = 20.0 + 3.0 * np.cos(t) * math.cos(az) - 1.0 * np.sin(t) * math.sin(az)
    assert shapely.covers(poly, shapely.points(ex, ey)).all()
    # Its far end lies along the azimuth, 3 m out (and a little more).
    tip = shapely.Point(10.0 + 3.0 * math.sin(az), 20.0 + 3.0 * math.cos(az))
    assert poly.covers(tip) and not poly.covers(shapely.Point(10.0 + 3.1 * math.sin(az), 20.0 + 3.1))
    with pytest.raises(FenceInputError, match="positive"):
        ellipse_polygon(0.0, 0.0, 1.0, 0.0, 0.0)


# --------------------------------------------------------------------------- alerts


def test_alerts_inside_and_quiet(fence: Fence) -> None:
    targets = make_targets(
        [
            {"X": 0.0, "Y": -10.0},  # upstream slope: alarm
            {"X": 0.0, "Y": 0.0},  # crest road centre: nothing
            {"X": 0.0, "Y": 10.0},  # downstream slope: warn
            {"X": 0.0, "Y": 200.0},  # nowhere: nothing
        ]
    )
    alerts = fence_alerts(targets, fence)
    assert list(alerts.columns) == list(ALERT_COLUMNS)
    assert list(alerts["target_id"]) == ["DJI_0000_W.JPG#1", "DJI_0002_W.JPG#1"]
    assert list(alerts["zone"]) == ["upstream slope", "downstream slope"]
    assert list(alerts["rule"]) == ["alarm", "warn"]
    assert list(alerts["status"]) == ["inside", "inside"]
    np.testing.assert_allclose(alerts["ellipse_major_m"], 0.05 * K95, atol=1e-4)
    np.testing.assert_allclose(alerts["ellipse_azimuth_deg"], 90.0)
    assert alerts["time"].is_monotonic_increasing


def test_alerts_boundary_depends_on_sigma(fence: Fence) -> None:
    # 5 cm outside the upstream alarm zone, on the crest road.
    targets = make_targets([{"X": 0.0, "Y": -2.95, "sigma": 0.10}, {"X": 0.0, "Y": -2.95, "sigma": 0.01}])
    alerts = fence_alerts(targets, fence)
    assert len(alerts) == 1
    row = alerts.iloc[0]
    assert (row["target_id"], row["zone"], row["rule"], row["status"]) == (
        "DJI_0000_W.JPG#1",
        "upstream slope",
        "alarm",
        "boundary",
    )
    assert row["ellipse_major_m"] == pytest.approx(0.10 * K95, abs=1e-4)


def test_alerts_boundary_through_the_height_band(fence: Fence) -> None:
    # In plan inside the spillway channel, 5 cm above its band: reached only with σz = 10 cm.
    targets = make_targets(
        [
            {"X": 35.0, "Y": 10.0, "Z": 10.05, "cov_zz": 0.10**2},
            {"X": 35.0, "Y": 10.0, "Z": 10.05, "cov_zz": 0.01**2},
        ]
    )
    alerts = fence_alerts(targets, fence)
    got = sorted(zip(alerts["target_id"], alerts["zone"], alerts["status"], strict=True))
    assert got == [
        ("DJI_0000_W.JPG#1", "downstream slope", "inside"),
        ("DJI_0000_W.JPG#1", "spillway channel", "boundary"),
        ("DJI_0001_W.JPG#1", "downstream slope", "inside"),
    ]


def test_alerts_inside_one_zone_and_near_another(fence: Fence) -> None:
    # On the downstream slope, 10 cm from the spillway channel's edge x = 30, σ = 10 cm.
    alerts = fence_alerts(make_targets([{"X": 29.9, "Y": 10.0, "sigma": 0.10}]), fence)
    assert list(zip(alerts["zone"], alerts["status"], strict=True)) == [
        ("downstream slope", "inside"),
        ("spillway channel", "boundary"),
    ]
    # Overlap: inside both the warn slope and the alarm channel -> one row each.
    both = fence_alerts(make_targets([{"X": 35.0, "Y": 10.0}]), fence)
    assert list(zip(both["zone"], both["rule"], strict=True)) == [
        ("downstream slope", "warn"),
        ("spillway channel", "alarm"),
    ]


def test_alerts_kinds_and_sorting(fence: Fence) -> None:
    targets = make_targets(
        [
            {"X": 0.0, "Y": -10.0, "kind": "laser", "method": "laser"},
            {"X": 5.0, "Y": -10.0},
        ]
    )
    targets = targets.iloc[::-1].reset_index(drop=True)  # input order must not matter
    assert list(fence_alerts(targets, fence)["kind"]) == ["person"]
    both = fence_alerts(targets, fence, kinds=("person", "laser"))
    assert list(both["kind"]) == ["laser", "person"]  # by time
    assert len(fence_alerts(targets, fence, kinds=None)) == 2


def test_alerts_without_covariance_and_flat_ellipse(fence: Fence) -> None:
    targets = make_targets(
        [
            {"X": 0.0, "Y": -2.95, "cov_xx": np.nan, "cov_yy": np.nan},  # no planar covariance
            {"X": 0.0, "Y": -2.95, "cov_xx": 0.0, "cov_yy": 0.01},  # flat along Y, σ = 10 cm
            {"X": 0.0, "Y": -2.95, "cov_xx": 0.01, "cov_yy": 0.0},  # flat along X: stays out
        ]
    )
    alerts = fence_alerts(targets, fence)
    assert list(alerts["target_id"]) == ["DJI_0001_W.JPG#1"]
    assert list(alerts["status"]) == ["boundary"]


def test_alerts_empty_and_errors(fence: Fence) -> None:
    empty = fence_alerts(empty_targets(), fence)
    assert list(empty.columns) == list(ALERT_COLUMNS) and empty.empty
    none_near = fence_alerts(make_targets([{"X": 0.0, "Y": 0.0}]), fence)
    assert list(none_near.columns) == list(ALERT_COLUMNS) and none_near.empty
    with pytest.raises(FenceInputError, match="lacks column"):
        fence_alerts(make_targets([{"X": 0.0, "Y": 0.0}]).drop(columns="cov_xy"), fence)
    with pytest.raises(FenceInputError, match="no plan position"):
        fence_alerts(make_targets([{"X": np.nan, "Y": 0.0}]), fence)
    with pytest.raises(FenceInputError, match=re.escape("DJI_0000_W.JPG#1")):
        fence_alerts(make_targets([{"X": 0.0, "Y": 0.0, "cov_xy": 1.0}]), fence)
    with pytest.raises(ConfigError):
        fence_alerts(make_targets([{"X": 0.0, "Y": 0.0}]), fence, confidence=1.0)


# --------------------------------------------------------------------------- dwell


def _dwell_scene() -> pd.DataFrame:
    rng = np.random.default_rng(3)
    rows: list[dict[str, Any]] = []
    # Someone staying on the downstream slope: 4 images of one epoch, ~0.3 m jitter.
    for _ in range(4):
        rows.append({"X": 10.0 + rng.normal(0, 0.3), "Y": 20.0 + rng.normal(0, 0.3), "epoch": EPOCHS[0]})
    # A regular on the upstream slope: one image in each of 3 epochs.
    for epoch in EPOCHS:
        rows.append({"X": -20.0 + rng.normal(0, 0.3), "Y": -15.0 + rng.normal(0, 0.3), "epoch": epoch})
    # Scattered single sightings, far apart.
    for x, y in [(30.0, 30.0), (-30.0, 30.0), (0.0, -35.0)]:
        rows.append({"X": x, "Y": y, "epoch": EPOCHS[1]})
    targets = make_targets(rows)
    # Give each epoch its own flight: times follow the epoch date, image names repeat.
    targets["time"] = (
        pd.to_datetime(targets["epoch"])
        + pd.to_timedelta(9, "h")
        + pd.to_timedelta(np.arange(len(targets)) * 10, "s")
    )
    return targets


def test_dwell_records_stay_and_return(fence: Fence) -> None:
    targets = _dwell_scene()
    records = dwell_records(targets, fence=fence)
    assert list(records.columns) == list(DWELL_COLUMNS)
    assert list(records["place_id"]) == ["P001", "P002"]
    stay, regular = records.iloc[0], records.iloc[1]
    assert (stay["n_observations"], stay["n_images"], stay["n_epochs"]) == (4, 4, 1)
    assert stay["epochs"] == EPOCHS[0]
    assert stay["duration_s"] == pytest.approx(30.0)
    assert (stay["X"], stay["Y"]) == pytest.approx(
        (targets["X"].iloc[:4].mean(), targets["Y"].iloc[:4].mean())
    )
    dist = np.hypot(targets["X"].iloc[:4] - stay["X"], targets["Y"].iloc[:4] - stay["Y"])
    assert stay["radius_m"] == pytest.approx(dist.max())
    assert (stay["zone"], stay["rule"]) == ("downstream slope", "warn")
    assert (regular["n_epochs"], regular["n_images"]) == (3, 3)
    assert regular["epochs"] == ",".join(EPOCHS)
    assert regular["duration_s"] == 0.0
    assert regular["first_time"] < regular["last_time"]
    assert (regular["zone"], regular["rule"]) == ("upstream slope", "alarm")


def test_dwell_thresholds_and_no_fence() -> None:
    targets = _dwell_scene()
    records = dwell_records(targets, min_images=5, min_epochs=4)
    assert records.empty and list(records.columns) == list(DWELL_COLUMNS)
    only_stay = dwell_records(targets, min_images=4, min_epochs=4)
    assert list(only_stay["n_images"]) == [4]
    assert only_stay["zone"].isna().all() and only_stay["rule"].isna().all()
    # Scattered sightings alone are no dwell record.
    assert dwell_records(targets.iloc[7:]).empty


def test_dwell_single_linkage_chains() -> None:
    # Five sightings 1.5 m apart in a line: one place with radius 2 m, five with 1 m.
    targets = make_targets([{"X": 1.5 * i, "Y": 0.0} for i in range(5)])
    chained = dwell_records(targets, radius_m=2.0)
    assert len(chained) == 1 and chained.iloc[0]["radius_m"] == pytest.approx(3.0)
    assert dwell_records(targets, radius_m=1.0).empty


def test_dwell_counts_images_not_observations() -> None:
    # Two people together in one photograph and once more in another: 3 observations, 2 images.
    targets = make_targets(
        [
            {"X": 0.0, "Y": 0.0, "image": "A.JPG"},
            {"X": 0.5, "Y": 0.0, "image": "A.JPG"},
            {"X": 0.2, "Y": 0.1, "image": "B.JPG"},
        ]
    )
    assert dwell_records(targets, min_images=3).empty
    record = dwell_records(targets, min_images=2).iloc[0]
    assert (record["n_observations"], record["n_images"], record["n_epochs"]) == (3, 2, 1)
    # The same file name in another epoch is another image.
    again = pd.concat([targets, make_targets([{"X": 0.1, "Y": 0.0, "image": "A.JPG", "epoch": EPOCHS[1]}])])
    assert dwell_records(again, min_images=3, min_epochs=3).empty
    assert dwell_records(again, min_images=3, min_epochs=2).iloc[0]["n_images"] == 3


def test_dwell_ignores_other_kinds_and_empty_input() -> None:
    targets = make_targets([{"X": 0.0, "Y": 0.0, "kind": "laser"} for _ in range(4)])
    assert dwell_records(targets).empty
    assert len(dwell_records(targets, kinds=("laser",))) == 1
    empty = dwell_records(empty_targets())
    assert empty.empty and list(empty.columns) == list(DWELL_COLUMNS)
    assert str(empty["first_time"].dtype) == "datetime64[ns]"
    with pytest.raises(ConfigError):
        dwell_records(targets, radius_m=0.0)
    with pytest.raises(ConfigError):
        dwell_records(targets, min_images=0)
    with pytest.raises(FenceInputError, match="to_datetime"):
        dwell_records(targets.assign(time="09:00"), kinds=None)


# --------------------------------------------------------------------------- hotspots


def test_hotspot_counts_and_cells() -> None:
    targets = _dwell_scene()
    grid = hotspot_grid(targets, cell_m=5.0)
    assert list(grid.columns) == list(HOTSPOT_COLUMNS)
    assert grid["n_observations"].sum() == len(targets)
    assert grid["n_presences"].sum() == len(targets)  # one target per image here
    np.testing.assert_allclose(grid["x_min"], grid["ix"] * 5.0)
    np.testing.assert_allclose(grid["y_max"] - grid["y_min"], 5.0)
    for _, cell in grid.iterrows():
        inside = targets[
            (targets["X"] >= cell["x_min"])
            & (targets["X"] < cell["x_max"])
            & (targets["Y"] >= cell["y_min"])
            & (targets["Y"] < cell["y_max"])
        ]
        assert len(inside) == cell["n_observations"]
    top = grid.iloc[0]
    assert top["rank"] == 1 and top["n_presences"] == grid["n_presences"].max()
    assert grid["rank"].is_monotonic_increasing


def test_hotspot_presence_counts_an_image_once() -> None:
    targets = make_targets(
        [
            {"X": -0.1, "Y": 0.5, "image": "A.JPG"},
            {"X": -0.2, "Y": 0.6, "image": "A.JPG"},  # same photograph, same cell
            {"X": -0.3, "Y": 0.7, "image": "B.JPG"},
            {"X": 7.0, "Y": 0.5, "image": "A.JPG", "epoch": EPOCHS[1]},
        ]
    )
    grid = hotspot_grid(targets, cell_m=5.0)
    first = grid.iloc[0]
    assert (first["ix"], first["iy"], first["x_min"], first["x_max"]) == (-1, 0, -5.0, 0.0)
    assert (first["n_observations"], first["n_presences"], first["n_epochs"], first["rank"]) == (3, 2, 1, 1)
    second = grid.iloc[1]
    assert (second["ix"], second["n_presences"], second["rank"]) == (1, 1, 2)


def test_hotspot_ties_share_a_rank_and_empty_input() -> None:
    grid = hotspot_grid(make_targets([{"X": 1.0, "Y": 1.0}, {"X": 11.0, "Y": 1.0}]), cell_m=5.0)
    assert list(grid["rank"]) == [1, 1] and list(grid["ix"]) == [0, 2]
    empty = hotspot_grid(empty_targets())
    assert empty.empty and list(empty.columns) == list(HOTSPOT_COLUMNS)
    with pytest.raises(ConfigError):
        hotspot_grid(empty_targets(), cell_m=-1.0)


# --------------------------------------------------------------------------- GeoJSON


def test_points_geojson_round_trip(fence: Fence, tmp_path: Any) -> None:
    targets = make_targets([{"X": 0.0, "Y": -10.0}, {"X": 0.0, "Y": 10.0, "Z": np.nan}])
    alerts = fence_alerts(targets, fence)
    doc = points_geojson(alerts, properties=["target_id", "time", "zone", "rule", "Z"])
    back = json.loads(json.dumps(doc, allow_nan=False))
    assert back["type"] == "FeatureCollection" and back["crs_note"] == CRS_NOTE
    assert len(back["features"]) == 2
    first, second = back["features"]
    assert first["geometry"] == {"type": "Point", "coordinates": [0.0, -10.0, 5.0]}
    assert second["geometry"]["coordinates"] == [0.0, 10.0]  # no height known
    assert first["properties"]["time"] == "2024-05-06T09:00:00"
    assert second["properties"]["Z"] is None
    assert first["properties"]["rule"] == "alarm"

    path = write_geojson(doc, tmp_path / "alerts.geojson")
    assert json.loads(path.read_text(encoding="utf-8")) == back
    assert [p.name for p in tmp_path.iterdir()] == ["alerts.geojson"]  # no temporary file left


def test_cells_geojson_and_write(tmp_path: Any) -> None:
    grid = hotspot_grid(_dwell_scene(), cell_m=5.0)
    doc = cells_geojson(grid)
    back = json.loads(json.dumps(doc, allow_nan=False))
    assert len(back["features"]) == len(grid)
    for feature, (_, cell) in zip(back["features"], grid.iterrows(), strict=True):
        ring = feature["geometry"]["coordinates"][0]
        assert ring[0] == ring[-1] and len(ring) == 5
        poly = shapely.Polygon(ring)
        assert poly.area == pytest.approx(25.0) and poly.exterior.is_ccw
        assert feature["properties"]["n_presences"] == cell["n_presences"]
    # write_geojson adds the note to a bare document and replaces an existing file.
    path = tmp_path / "cells.geojson"
    path.write_text("old", encoding="utf-8")
    write_geojson({"type": "FeatureCollection", "features": back["features"]}, path)
    written = json.loads(path.read_text(encoding="utf-8"))
    assert written["crs_note"] == CRS_NOTE and len(written["features"]) == len(grid)


def test_geojson_empty_and_unsafe(tmp_path: Any) -> None:
    empty = points_geojson(dwell_records(empty_targets()), properties=["place_id", "first_time"])
    assert empty["features"] == [] and empty["crs_note"] == CRS_NOTE
    assert cells_geojson(hotspot_grid(empty_targets()))["features"] == []
    with pytest.raises(FenceInputError, match="lacks column"):
        points_geojson(empty_targets(), properties=["no_such_column"])
    with pytest.raises(FenceInputError, match="not JSON-safe"):
        write_geojson({"type": "FeatureCollection", "features": [], "x": float("nan")}, tmp_path / "bad.json")
    assert list(tmp_path.iterdir()) == []


def test_json_safe_values() -> None:
    assert json_safe(pd.NaT) is None and json_safe(None) is None and json_safe(np.float64("inf")) is None
    assert json_safe(np.datetime64("2024-05-06T09:30:00")) == "2024-05-06T09:30:00"
    assert json_safe(np.datetime64("NaT")) is None
    assert json_safe(pd.Timedelta(seconds=90)) == 90.0
    assert json_safe(np.bool_(True)) is True and json_safe(np.float32(0.5)) == 0.5


def test_the_fence_files_and_their_counts(tmp_path: Any) -> None:
    """save_fence writes alerts, dwell records and hotspots as CSV and GeoJSON in the dam
    frame and counts alerts by rule and status; an empty flight writes empty files."""
    from damwatch.dataset import LocaliseOutputs
    from damwatch.fence.outputs import FenceCounts, save_fence
    from damwatch.fence.watch import watch
    from damwatch.params import FenceParams

    zones = [
        FenceZone(name="upstream slope", rule="alarm", polygon=[(-40, -40), (40, -40), (40, -3), (-40, -3)]),
        FenceZone(name="downstream slope", rule="warn", polygon=[(-40, 3), (40, 3), (40, 40), (-40, 40)]),
    ]
    targets = make_targets([{"X": 0.0, "Y": -10.0}, {"X": 5.0, "Y": -12.0}, {"X": 0.0, "Y": 10.0}])
    out = LocaliseOutputs(tmp_path)
    counts = save_fence(out, watch(targets, targets, zones, FenceParams(), confidence=0.95))
    assert counts.alerts == 3 and counts.alerts_by_rule == {"alarm/inside": 2, "warn/inside": 1}
    assert len(pd.read_csv(out.table("alerts", ".csv"))) == 3
    doc = json.loads(out.table("alerts", ".geojson").read_text())
    assert (
        doc["crs_note"] == CRS_NOTE and [f["properties"]["rule"] for f in doc["features"]].count("alarm") == 2
    )
    assert counts.hotspot_cells == len(json.loads(out.hotspots.read_text())["features"]) > 0
    empty = save_fence(
        LocaliseOutputs(tmp_path / "none"),
        watch(targets.iloc[:0], targets.iloc[:0], zones, FenceParams(), confidence=0.95),
    )
    assert empty == FenceCounts(alerts=0, alerts_by_rule={}, dwell_records=0, hotspot_cells=0)
    assert empty.line() == "0 alerts, 0 dwell records, 0 hotspot cells"


def test_the_targets_files(tmp_path: Any) -> None:
    from damwatch.dataset import LocaliseOutputs
    from damwatch.localise.outputs import TARGET_PROPERTIES, save_targets

    targets = make_targets([{"X": 0.0, "Y": -10.0}, {"X": 5.0, "Y": 12.0}])
    targets = targets.assign(ellipse_major_m=0.12, ellipse_minor_m=0.08, ellipse_azimuth_deg=30.0)
    out = LocaliseOutputs(tmp_path / "run")
    save_targets(out, targets)
    assert pd.read_csv(out.table("targets", ".csv"))["X"].tolist() == [0.0, 5.0]
    features = json.loads(out.table("targets", ".geojson").read_text())["features"]
    assert [f["geometry"]["coordinates"][:2] for f in features] == [[0.0, -10.0], [5.0, 12.0]]
    assert set(features[0]["properties"]) <= {*TARGET_PROPERTIES, "Z"}
    assert features[1]["properties"]["ellipse_major_m"] == 0.12
