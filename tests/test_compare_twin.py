"""The epoch change on the twin: the crest made to settle by a known amount is found, nothing else."""

from __future__ import annotations

import numpy as np
import pytest

from damwatch.clouds.io import Cloud
from damwatch.compare.pipeline import epoch_change
from damwatch.compare.prepare import REGIONS
from damwatch.params import CompareParams, SettlementParams, SynthParams
from damwatch.synth.scan import TEST_ANGULAR_STEP_DEG, default_stations, simulate_scan
from damwatch.synth.settlement import settled, settlement_m
from damwatch.synth.twin import _regions, build_world, seeded_rng

AMOUNT_M = 0.10


@pytest.fixture(scope="module")
def change():  # type: ignore[no-untyped-def]
    """Two scans of the tiny twin's dam (0.5° steps), the second after the crest settled 10 cm."""
    p = SynthParams(settlement=SettlementParams(epoch=1, amount_m=AMOUNT_M, x_from_m=-15.0, x_to_m=15.0))
    world = build_world(p)
    stations = default_stations(world.scene, angular_step_deg=TEST_ANGULAR_STEP_DEG)
    clouds = []
    for epoch in (0, 1):
        scan = simulate_scan(settled(world.scene, p.settlement, epoch), stations, seeded_rng(1, 8, epoch))
        clouds.append(Cloud(scan.points_m, np.zeros((0, 3), np.uint8), f"epoch {epoch}", len(scan.points_m)))
    g = world.geometry
    x, y0, y1 = g.crest_length_m / 2 + 5, g.upstream_toe_y_m - 5, g.downstream_toe_y_m + 5
    footprint = [(-x, y0), (x, y0), (x, y1), (-x, y1)]
    # the coarse test scan is sparse: a wider cylinder and core spacing than the defaults
    params = CompareParams(cylinder_radius_m=1.0, core_spacing_m=1.0)
    result = epoch_change(clouds[0], clouds[1], params, footprint=footprint, regions=_regions(g))
    return result, settlement_m(g, p.settlement, result.m3c2.core_m[:, 0], result.m3c2.core_m[:, 1])


def test_the_settled_crest_is_found_with_its_sign_and_size(change) -> None:  # type: ignore[no-untyped-def]
    result, truth = change
    r = result.m3c2
    full = np.isfinite(r.distance_m) & (truth >= AMOUNT_M - 1e-9)
    assert full.sum() >= 20
    lod = float(np.median(r.lod_m[full]))
    assert lod < AMOUNT_M / 2
    assert float(np.median(r.distance_m[full])) == pytest.approx(-AMOUNT_M, abs=lod)
    assert r.significant[full].mean() > 0.8
    areas = result.areas
    assert areas and all(a["sign"] == -1 for a in areas)
    biggest = areas[0]
    assert biggest["region"] == "crest" and biggest["area_m2"] >= 50
    assert -AMOUNT_M - biggest["median_lod_m"] <= biggest["median_m"] < -biggest["median_lod_m"]


def test_no_change_is_reported_elsewhere(change) -> None:  # type: ignore[no-untyped-def]
    result, truth = change
    r = result.m3c2
    still = np.isfinite(r.distance_m) & (truth == 0)
    assert still.sum() > 1000
    assert r.significant[still].mean() < 0.08  # 5 % by chance at 95 %, a little more at edges
    assert abs(float(np.median(r.distance_m[still]))) < 0.005
    for a in result.areas:  # every area lies where the crest settled
        x, y = a["centre_m"]
        assert -20.5 < x < 20.5 and abs(y) < 2.5 + 5.0 + 1.0, a
    doc = result.document()
    assert doc["m3c2"]["crest"]["share_significant"] > 0.2
    for region in ("upstream_slope", "downstream_slope", "surroundings"):
        assert doc["m3c2"][region]["share_significant"] < 0.1, (region, doc["m3c2"][region])
    assert set(doc["m3c2"]) == {"overall", *REGIONS}
