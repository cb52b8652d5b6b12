"""Accuracy over the flight volume (paper Fig. 5) and its figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from damwatch.errors import DegenerateGeometryError
from damwatch.params import SiteParams
from damwatch.plots import error_by_height
from damwatch.synth.truth import site_transform
from damwatch.transform.accuracy import HEIGHT_BANDS_M, accuracy_by_height, volume_points

CREST_Z = 300.0
CENTRES = np.array([[-60.0, -40.0, 320.0], [60.0, 80.0, 420.0], [0.0, 10.0, 360.0]])


def test_points_fill_the_flight_volume_with_exact_geodetic_coordinates() -> None:
    truth = site_transform(SiteParams())
    pts = volume_points(truth, CENTRES, CREST_Z, 500, np.random.default_rng(3))
    assert pts.local_m.shape == (500, 3)
    assert pts.local_m[:, 0].min() >= -60.0 and pts.local_m[:, 0].max() <= 60.0
    assert pts.local_m[:, 2].min() >= CREST_Z and pts.local_m[:, 2].max() <= 420.0
    back = truth.forward(pts.lat_deg, pts.lon_deg, pts.h_ellps_m)
    np.testing.assert_allclose(back, pts.local_m, atol=1e-6)
    # the same generator state gives the same points
    again = volume_points(truth, CENTRES, CREST_Z, 500, np.random.default_rng(3))
    np.testing.assert_array_equal(again.local_m, pts.local_m)


def test_the_truth_scores_zero_and_an_offset_anomaly_scores_its_offset() -> None:
    site = SiteParams()
    truth = site_transform(site)
    pts = volume_points(truth, CENTRES, CREST_Z, 800, np.random.default_rng(0))
    exact = accuracy_by_height(truth, pts)
    assert exact["rmse_planar_m"] < 1e-6 and exact["rmse_vertical_m"] < 1e-6
    shifted = site_transform(site.model_copy(update={"anomaly_m": site.anomaly_m + 0.05}))
    acc = accuracy_by_height(shifted, pts)
    assert acc["rmse_vertical_m"] == pytest.approx(0.05, abs=1e-6)
    assert acc["rmse_planar_m"] < 1e-6
    # every band with points is listed, and the bands' counts add up
    assert [b["above_crest_m"] for b in acc["by_height"]] == [list(b) for b in HEIGHT_BANDS_M]
    assert sum(b["n"] for b in acc["by_height"]) == 800
    assert all(b["rmse_vertical_m"] == pytest.approx(0.05, abs=1e-6) for b in acc["by_height"])


def test_an_empty_volume_is_refused() -> None:
    truth = site_transform(SiteParams())
    with pytest.raises(DegenerateGeometryError, match="flight volume is empty"):
        volume_points(truth, np.zeros((0, 3)), CREST_Z, 10, np.random.default_rng(0))
    with pytest.raises(DegenerateGeometryError, match="none above the crest"):
        volume_points(truth, CENTRES - [0, 0, 200], CREST_Z, 10, np.random.default_rng(0))


def test_the_figure_is_written_as_png_and_a_stable_svg(tmp_path: Path) -> None:
    truth = site_transform(SiteParams())
    pts = volume_points(truth, CENTRES, CREST_Z, 200, np.random.default_rng(1))
    shifted = site_transform(SiteParams().model_copy(update={"anomaly_m": SiteParams().anomaly_m + 0.02}))
    results = {"uav_four_param_h2": accuracy_by_height(shifted, pts)}
    first = error_by_height(results, tmp_path / "a" / "fig5")
    second = error_by_height(results, tmp_path / "b" / "fig5")
    assert [p.suffix for p in first] == [".png", ".svg"]
    assert first[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svg = first[1].read_text()
    assert "uav_four_param_h2" in svg and "height above the crest" in svg
    assert svg == second[1].read_text()  # no date, fixed ids: the same data give the same file
