"""The ground sampling distance at a frame's centre decides whether it is searched for people."""

from __future__ import annotations

import pytest

from damwatch.camera import h20t_wide, h20t_zoom
from damwatch.detect.gsd import frame_gsd_m
from damwatch.ingest.dji import ImageMetadata


def test_nadir_oblique_and_laser() -> None:
    fx = h20t_wide().fx
    nadir = ImageMetadata(rel_alt_m=70.0, gimbal_pitch_deg=-90.0, width=4056, height=3040)
    assert frame_gsd_m(nadir) == pytest.approx(70.0 / fx)  # 2.4 cm a pixel at 70 m
    # the tiny twin's 800 px frames: five times coarser
    small = ImageMetadata(rel_alt_m=70.0, gimbal_pitch_deg=-90.0, width=800, height=600)
    assert frame_gsd_m(small) == pytest.approx(70.0 / fx * 4056 / 800, rel=1e-3)
    # an oblique: the slant range to flat ground at the take-off's height
    oblique = ImageMetadata(rel_alt_m=40.0, gimbal_pitch_deg=-30.0, width=4056, height=3040)
    assert frame_gsd_m(oblique) == pytest.approx(80.0 / fx)
    # the laser's range wins where it fired; a zoom shot at its focal length
    zoom = ImageMetadata(
        rel_alt_m=40.0, gimbal_pitch_deg=-30.0, lrf_distance_m=45.0, width=5184, height=3888,
        image_source="ZoomCamera", focal_length_mm=24.7,
    )  # fmt: skip
    assert frame_gsd_m(zoom) == pytest.approx(45.0 / h20t_zoom(24.7).fx)
    assert frame_gsd_m(zoom) < 0.003


@pytest.mark.parametrize(
    "meta",
    [
        ImageMetadata(rel_alt_m=40.0, gimbal_pitch_deg=-2.0, width=800, height=600),  # near level
        ImageMetadata(gimbal_pitch_deg=-90.0, width=800, height=600),  # no height
        ImageMetadata(rel_alt_m=40.0, width=800, height=600),  # no pitch
        ImageMetadata(rel_alt_m=-5.0, gimbal_pitch_deg=-90.0, width=800, height=600),  # below take-off
        ImageMetadata(  # a zoom image without its focal length
            rel_alt_m=40.0, gimbal_pitch_deg=-90.0, width=800, height=600, image_source="ZoomCamera"
        ),
    ],
)
def test_what_the_metadata_cannot_tell_is_none(meta: ImageMetadata) -> None:
    assert frame_gsd_m(meta) is None


def test_a_camera_past_the_vertical_is_taken_as_nadir() -> None:
    past = ImageMetadata(rel_alt_m=70.0, gimbal_pitch_deg=-100.0, width=4056, height=3040)
    assert frame_gsd_m(past) == pytest.approx(70.0 / h20t_wide().fx)
