"""Cold regions placed on the dam: pixel footprints, centroids and outlines, status, fusion."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely import Polygon

from damwatch.camera import Intrinsics, Pose
from damwatch.damconfig import DamConfig
from damwatch.localise.surface import Surface
from damwatch.params import ThermalParams
from damwatch.thermal.criterion import detect_cold
from damwatch.thermal.fuse import (
    ThermalView,
    anomalies_frame,
    anomalies_geojson,
    detect_flight,
    fuse_regions,
)
from damwatch.thermal.place import PlacedRegion, Zones, pixel_footprints, place_regions

CAM = Intrinsics(320, 256, 562.5, 562.5, 160.0, 128.0)
P = ThermalParams()


def _plane(z0: float = 100.0, slope: float = 0.0) -> Surface:
    """A plane z = z0 + slope·y over ±200 m."""
    v = np.array([[-200.0, -200.0], [200.0, -200.0], [200.0, 200.0], [-200.0, 200.0]])
    z = z0 + slope * v[:, 1]
    return Surface.from_mesh(np.column_stack([v, z]), np.array([[0, 1, 2], [0, 2, 3]]))


def _nadir(x: float, y: float, z: float) -> Pose:
    return Pose.from_gimbal(np.array([x, y, z]), 0.0, -90.0)


@given(st.floats(20.0, 120.0), st.floats(0.0, 0.6))
@settings(max_examples=10, deadline=None)
def test_footprints_of_a_nadir_view(height: float, slope: float) -> None:
    surface = _plane(100.0, slope)
    fp = pixel_footprints(surface, CAM, _nadir(0.0, 0.0, 100.0 + height))
    # near the image centre a pixel covers (H/f)² / cos(tilt) of the tilted plane
    expected = (height / CAM.fx) ** 2 * math.sqrt(1 + slope**2)
    assert fp.area_m2[128, 160] == pytest.approx(expected, rel=0.02)
    # the footprints tile the ground: their sum is the area of the cast image outline
    total = float(np.nansum(fp.area_m2))
    corners = fp.centres_m[[0, 0, -1, -1], [0, -1, -1, 0], :2]
    assert total == pytest.approx(Polygon(corners).area * math.sqrt(1 + slope**2), rel=0.03)


def _disc_image(radius_px: float, centre_uv: tuple[float, float], dt: float = -3.0) -> np.ndarray:
    vv, uu = np.mgrid[0:256, 0:320]
    disc = (uu + 0.5 - centre_uv[0]) ** 2 + (vv + 0.5 - centre_uv[1]) ** 2 <= radius_px**2
    return np.asarray(27.0 + np.random.default_rng(1).normal(0.0, 0.05, (256, 320)) + dt * disc)


def test_a_disc_placed_on_the_ground() -> None:
    surface = _plane()
    pose = _nadir(10.0, 20.0, 160.0)  # 60 m: 0.107 m pixels
    gsd = 60.0 / CAM.fx
    # the disc at pixel (200, 100): east of and north of the image centre
    img = _disc_image(20.0, (200.0, 100.0))
    fp = pixel_footprints(surface, CAM, pose)
    det = detect_cold(img, P, pixel_area_m2=fp.area_m2)
    zones = Zones(None, ())
    (r,) = place_regions("a.tif", det, fp, surface, CAM, pose, zones)
    expect = np.array(
        [10.0 + (200.0 - 160.0) * gsd, 20.0 + (128.0 - 100.0) * gsd, 100.0]
    )  # image up is +Y for azimuth 0
    np.testing.assert_allclose(r.centroid_m, expect, atol=0.5 * gsd)
    assert r.area_m2 == pytest.approx(math.pi * (20.0 * gsd) ** 2, rel=0.05)
    assert r.outline.area == pytest.approx(r.area_m2, rel=0.05)
    assert r.outline.contains(r.outline.centroid)
    assert r.status == "alarm"
    # the region as the per-image task stores it (strict JSON) and back: every value to the bit
    back = PlacedRegion.from_record(json.loads(json.dumps(r.record(), allow_nan=False)))
    assert back.outline.equals_exact(r.outline, tolerance=0.0) and back.centroid_px == r.centroid_px
    assert back.centroid_m.tobytes() == r.centroid_m.tobytes()
    assert [getattr(back, f) for f in ("area_m2", "dt_mean_k", "dt_min_k", "score", "status", "zone")] == [
        getattr(r, f) for f in ("area_m2", "dt_mean_k", "dt_min_k", "score", "status", "zone")
    ]


def test_status_from_footprint_and_exclusions() -> None:
    cfg = DamConfig.model_validate(
        {
            "name": "d",
            "footprint": [[-10, -10], [10, -10], [10, 10], [-10, 10]],
            "exclusion_zones": [{"name": "drain", "polygon": [[-20, 8], [20, 8], [20, 12], [-20, 12]]}],
        }
    )
    zones = Zones.from_config(cfg)
    assert zones.status(0.0, 0.0) == ("alarm", "")
    assert zones.status(15.0, 0.0) == ("outside", "")
    assert zones.status(0.0, 9.0) == ("excluded", "drain")
    assert zones.status(15.0, 9.0) == ("excluded", "drain")
    assert Zones(None, ()).status(1e6, 1e6) == ("alarm", "")


def test_bad_zone_polygons_are_refused() -> None:
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="footprint"):
        DamConfig.model_validate({"name": "d", "footprint": [[0, 0], [1, 1], [2, 2]]})
    with pytest.raises(ValidationError, match="exclusion zone 'x'"):
        DamConfig.model_validate(
            {"name": "d", "exclusion_zones": [{"name": "x", "polygon": [[0, 0], [1, 1], [1, 0], [0, 1]]}]}
        )


def _views(shift_px: float) -> list[ThermalView]:
    """Two images of one disc from camera centres 4 m apart, and a third of another disc."""
    a = ThermalView("a.tif", _disc_image(20.0, (160.0, 128.0)), CAM, _nadir(0.0, 0.0, 160.0))
    gsd = 60.0 / CAM.fx
    b = ThermalView(
        "b.tif", _disc_image(20.0, (160.0 - 4.0 / gsd + shift_px, 128.0)), CAM, _nadir(4.0, 0.0, 160.0)
    )
    c = ThermalView("c.tif", _disc_image(15.0, (80.0, 60.0)), CAM, _nadir(0.0, 0.0, 160.0))
    return [a, b, c]


def test_one_patch_in_two_images_is_one_anomaly() -> None:
    surface = _plane()
    zones = Zones(Polygon([(-8, -8), (8, -8), (8, 8), (-8, 8)]), ())
    flight = detect_flight(_views(0.0), surface, P, zones)
    assert len(flight.regions) == 3
    assert [a.views for a in flight.anomalies] == [2, 1]
    one = flight.anomalies[0]
    np.testing.assert_allclose(one.centroid_m[:2], [0.0, 0.0], atol=0.06)
    assert one.spread_xy_m < 0.06 and one.images == ("a.tif", "b.tif")
    assert one.status == "alarm"
    gsd = 60.0 / CAM.fx
    assert one.area_m2 == pytest.approx(math.pi * (20 * gsd) ** 2, rel=0.05)
    other = flight.anomalies[1]  # at pixel (80, 60): 8.5 m west, 7.3 m north: off the footprint
    assert other.status == "outside"
    df = anomalies_frame(flight.anomalies)
    assert list(df["id"]) == ["A01", "A02"] and list(df["views"]) == [2, 1]
    doc = anomalies_geojson(flight.anomalies, epoch="2024-05-06")
    assert doc["features"][0]["geometry"]["type"] == "Polygon"
    assert doc["features"][0]["properties"]["status"] == "alarm"
    assert [f["regions"] for f in flight.per_image] == [1, 1, 1]


def test_disjoint_regions_or_one_image_are_not_fused() -> None:
    surface = _plane()
    # the second view's disc 60 px (6.4 m) away: a different place on the ground
    flight = detect_flight(_views(60.0), surface, P, Zones(None, ()))
    assert sorted(a.views for a in flight.anomalies) == [1, 1, 1]
    # regions of one image never merge, even when their outlines touch
    r = flight.regions[0]
    twin = PlacedRegion("a.tif", r.centroid_px, r.centroid_m, r.outline, r.area_m2, -3, -3, 1, "alarm", "")
    assert len(fuse_regions([r, twin], Zones(None, ()), 0.2)) == 2
    assert fuse_regions([], Zones(None, ()), 0.2) == []


def test_one_view_alone_is_unconfirmed_and_the_covering_images_are_counted() -> None:
    surface, zones = _plane(), Zones(None, ())
    # three discs, each found in one image only, where all three images saw the ground
    single = detect_flight(_views(60.0), surface, P, zones)
    assert [(a.views, a.covering, a.status) for a in single.anomalies] == [(1, 3, "unconfirmed")] * 3
    # one disc in two images: an alarm, ranked before the unconfirmed one
    fused = detect_flight(_views(0.0), surface, P, zones)
    assert [(a.id, a.views, a.covering, a.status) for a in fused.anomalies] == [
        ("A01", 2, 3, "alarm"),
        ("A02", 1, 3, "unconfirmed"),
    ]
    df = anomalies_frame(fused.anomalies)
    assert df["covering"].dtype == np.int64 and list(df["status"]) == ["alarm", "unconfirmed"]
    # alarm_min_views 1: every view alarms; 3: the two-view disc is unconfirmed too
    assert {
        a.status
        for a in detect_flight(_views(60.0), surface, ThermalParams(alarm_min_views=1), zones).anomalies
    } == {"alarm"}
    assert {
        a.status
        for a in detect_flight(_views(0.0), surface, ThermalParams(alarm_min_views=3), zones).anomalies
    } == {"unconfirmed"}
    # off the dam stays outside whatever the views
    off = Zones(Polygon([(100, 100), (110, 100), (110, 110)]), ())
    assert {a.status for a in detect_flight(_views(60.0), surface, P, off).anomalies} == {"outside"}
    # without the images' coverage, covering is the views
    assert [a.covering for a in fuse_regions(single.regions, zones, 0.2, min_views=2)] == [1, 1, 1]


def test_the_coverage_of_a_nadir_image_is_its_cast_rectangle() -> None:
    gsd = 60.0 / CAM.fx
    cov = pixel_footprints(_plane(), CAM, _nadir(5.0, -3.0, 160.0)).coverage()
    assert cov is not None
    assert cov.area == pytest.approx((CAM.width - 1) * (CAM.height - 1) * gsd**2, rel=0.01)
    np.testing.assert_allclose([cov.centroid.x, cov.centroid.y], [5.0, -3.0], atol=gsd)
    up = Pose.from_gimbal(np.array([0.0, 0.0, 160.0]), 0.0, 30.0)
    assert pixel_footprints(_plane(), CAM, up).coverage() is None


def test_an_image_off_the_surface_gives_nothing() -> None:
    up = Pose.from_gimbal(np.array([0.0, 0.0, 160.0]), 0.0, 30.0)  # looking at the sky
    flight = detect_flight(
        [ThermalView("sky.tif", _disc_image(20.0, (160.0, 128.0)), CAM, up)], _plane(), P, Zones(None, ())
    )
    assert flight.anomalies == [] and flight.per_image[0]["gsd_m"] is None
