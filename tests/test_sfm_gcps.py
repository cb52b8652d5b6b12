"""GCP table, ODM gcp_list.txt, Metashape marker CSV, and ArUco detection on twin renders."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from damwatch.camera import Intrinsics, Pose, project
from damwatch.errors import InputFileError, ProjectionError
from damwatch.params import SensorParams, SynthParams
from damwatch.projection import Projection
from damwatch.sfm.gcps import (
    GcpObservation,
    detect_in_folder,
    detect_markers,
    parse_odm_crs,
    read_gcp_table,
    read_metashape_markers,
    read_odm_gcp_list,
)
from damwatch.synth.flight import PROFILES, aim
from damwatch.synth.twin import TwinWorld, build_world, plan_epoch

SIZES = {f"DJI_{k:04d}_W.JPG": (800, 600) for k in range(1, 6)}


@pytest.fixture(scope="module")
def world() -> TwinWorld:
    return build_world(SynthParams(seed=1, sensors=SensorParams().exact()))


# ---------------------------------------------------------------------------- GCP table
def test_gcp_table_reads_the_twin_form_and_roles(tmp_path: Path) -> None:
    p = tmp_path / "gcps.csv"
    p.write_text(
        "name,X,Y,Z,lat,lon,h,role\n"
        "GCP01,-32.8333,-1.0667,300.0000,29.6001520400,106.4997090800,271.6098,\n"
        "# a comment\n"
        "\n"
        "GCP02,-27.7821,1.0667,300.0000,,,,check\n"
    )
    g = read_gcp_table(p)
    assert [x.name for x in g] == ["GCP01", "GCP02"] and [x.role for x in g] == ["control", "check"]
    assert g[0].local_m.tolist() == [-32.8333, -1.0667, 300.0]
    assert g[0].geodetic == pytest.approx((29.60015204, 106.49970908, 271.6098))
    assert g[1].geodetic is None
    q = tmp_path / "semi.csv"
    q.write_text("Name;x;y;z\nA;1;2;3\n")
    assert read_gcp_table(q)[0].local_m.tolist() == [1.0, 2.0, 3.0]


@pytest.mark.parametrize(
    ("text", "line", "fragment"),
    [
        ("name,X,Y\nA,1,2\n", 1, "lacks column(s) Z"),
        ("name,X,Y,Z\nA,1,2,3\nB,1,x,3\n", 3, "column 'Y': 'x' is not a number"),
        ("name,X,Y,Z\nA,1,2,3\nA,4,5,6\n", 3, "already used on line 2"),
        ("name,X,Y,Z,role\nA,1,2,3,control\nB,1,2,3,survey\n", 3, "role 'survey'"),
        ("name,X,Y,Z,lat,lon,h\nA,1,2,3,106.5,29.6,270\n", 2, "swapped"),
    ],
)
def test_gcp_table_errors_name_the_line(tmp_path: Path, text: str, line: int, fragment: str) -> None:
    p = tmp_path / "gcps.csv"
    p.write_text(text)
    with pytest.raises(InputFileError) as info:
        read_gcp_table(p)
    assert info.value.line == line and fragment in str(info.value)


# ---------------------------------------------------------------------------- ODM gcp_list.txt
def _odm_lines(world: TwinWorld, projection: Projection) -> tuple[list[str], dict[str, tuple[float, float]]]:
    lat, lon, h = world.gcp_geodetic[:4].T
    e, n = projection.forward(lat, lon)
    lines = [
        f"{e[k]:.4f} {n[k]:.4f} {h[k]:.4f} {100.25 + 50 * k} 200.75 DJI_{k + 1:04d}_W.JPG GCP{k + 1:02d}"
        for k in range(4)
    ]
    positions = {img: (float(lat.mean()), float(lon.mean())) for img in SIZES}
    return lines, positions


def test_odm_gcp_list_parses(world: TwinWorld, tmp_path: Path) -> None:
    lines, positions = _odm_lines(world, world.truth.projection)
    p = tmp_path / "gcp_list.txt"
    extra = "0 0 0 1 1 DJI_0099_W.JPG GCP09"  # an image not in this flight
    p.write_text("\n".join(["EPSG:4544", "# clicked by hand", lines[0], "", *lines[1:], extra]) + "\n")
    got = read_odm_gcp_list(p, image_sizes=SIZES, image_positions=positions)
    assert got.crs.to_epsg() == 4544 and got.header == "EPSG:4544"
    assert [r.observation.gcp for r in got.rows] == ["GCP01", "GCP02", "GCP03", "GCP04"]
    first = got.rows[0]
    # ODM/OpenSfM pixels count from the centre of the top-left pixel: +0.5 in the corner convention
    assert first.observation == GcpObservation("GCP01", "DJI_0001_W.JPG", 100.75, 201.25)
    assert first.line == 3 and first.geo_z == pytest.approx(world.gcp_geodetic[0, 2], abs=1e-4)
    assert len(got.skipped) == 1 and got.skipped[0].line == 8 and "DJI_0099_W.JPG" in got.skipped[0].reason
    corner = read_odm_gcp_list(p, image_sizes=SIZES, image_positions=None, pixel_origin="corner")
    assert corner.rows[0].observation.u_px == 100.25
    # no gcp_name: named by its coordinates; UTM header in ODM's own form
    utm = Projection.from_spec("EPSG:32648")
    ulines, _ = _odm_lines(world, utm)
    q = tmp_path / "utm.txt"
    q.write_text("WGS84 UTM 48N\n" + "\n".join(" ".join(x.split()[:6]) for x in ulines) + "\n")
    u = read_odm_gcp_list(q, image_sizes=SIZES, image_positions=positions)
    assert u.crs.to_epsg() == 32648 and u.rows[0].observation.gcp.count(",") == 2


@pytest.mark.parametrize(
    ("bad", "fragment"),
    [
        ("645000.0 3276000.0 270.0 100 200", "found 5 field(s)"),
        ("645000.0 3276000.0 abc 100 200 DJI_0001_W.JPG", "column 'geo_z': 'abc' is not a number"),
        (
            "645000.0 3276000.0 270.0 900.0 200 DJI_0002_W.JPG GCP01",
            "outside image 'DJI_0002_W.JPG' of 800×600",
        ),
    ],
)
def test_odm_gcp_list_bad_lines_name_their_line(
    world: TwinWorld, tmp_path: Path, bad: str, fragment: str
) -> None:
    lines, positions = _odm_lines(world, world.truth.projection)
    p = tmp_path / "gcp_list.txt"
    p.write_text("\n".join(["EPSG:4544", *lines[:2], bad, *lines[2:]]) + "\n")
    with pytest.raises(InputFileError) as info:
        read_odm_gcp_list(p, image_sizes=SIZES, image_positions=positions)
    assert info.value.line == 4 and "line 4" in str(info.value) and fragment in str(info.value)


def test_odm_gcp_list_header_that_is_no_crs(tmp_path: Path) -> None:
    p = tmp_path / "gcp_list.txt"
    p.write_text("645000.0 3276000.0 270.0 100 200 DJI_0001_W.JPG\n")
    with pytest.raises(InputFileError, match=r"line 1: the first line .* is not a coordinate system"):
        read_odm_gcp_list(p, image_sizes=SIZES, image_positions=None)
    assert parse_odm_crs("WGS84 UTM 33S").to_epsg() == 32733
    assert parse_odm_crs("+proj=utm +zone=48 +datum=WGS84 +units=m").is_projected


@pytest.mark.parametrize(
    ("written_in", "header", "suggested"),
    [
        ("EPSG:4544", "EPSG:4545", "EPSG:4544"),  # the neighbouring 3-degree Gauss–Krüger zone
        ("EPSG:32648", "WGS84 UTM 49N", "EPSG:32648"),  # the neighbouring UTM zone
        ("EPSG:4523", "EPSG:4544", "EPSG:4523"),  # eastings with the zone prefix 35
    ],
)
def test_odm_gcp_list_in_the_wrong_zone_is_a_clear_error(
    world: TwinWorld, tmp_path: Path, written_in: str, header: str, suggested: str
) -> None:
    lines, positions = _odm_lines(world, Projection.from_spec(written_in))
    p = tmp_path / "gcp_list.txt"
    p.write_text("\n".join([header, *lines]) + "\n")
    with pytest.raises(ProjectionError) as info:
        read_odm_gcp_list(p, image_sizes=SIZES, image_positions=positions)
    msg = str(info.value)
    assert "does not fit this flight" in msg and f"fit {suggested}" in msg, msg


def test_odm_gcp_list_leaves_out_a_lone_far_gcp(world: TwinWorld, tmp_path: Path) -> None:
    lines, positions = _odm_lines(world, world.truth.projection)
    x, *rest = lines[1].split()
    typo = " ".join([str(float(x) + 20000.0), *rest])  # one easting 20 km off
    p = tmp_path / "gcp_list.txt"
    p.write_text("\n".join(["EPSG:4544", lines[0], typo, *lines[2:]]) + "\n")
    got = read_odm_gcp_list(p, image_sizes=SIZES, image_positions=next(iter(positions.values())))
    assert [r.observation.gcp for r in got.rows] == ["GCP01", "GCP03", "GCP04"]
    assert got.skipped[0].line == 3 and "typo" in got.skipped[0].reason


# ---------------------------------------------------------------------------- Metashape
def test_metashape_marker_csv_forms(tmp_path: Path) -> None:
    a = tmp_path / "a.csv"
    a.write_text(
        "label,camera,x,y,enabled\nGCP01,DJI_0001_W.JPG,100.5,200.25,1\nGCP02,DJI_0001_W.JPG,300,400,1\n"
    )
    assert read_metashape_markers(a) == [
        GcpObservation("GCP01", "DJI_0001_W.JPG", 100.5, 200.25),
        GcpObservation("GCP02", "DJI_0001_W.JPG", 300.0, 400.0),
    ]
    b = tmp_path / "b.csv"
    b.write_text("# Marker;Camera;X;Y\nGCP01;DJI_0002_W;10;20\n")
    assert read_metashape_markers(b) == [GcpObservation("GCP01", "DJI_0002_W", 10.0, 20.0)]
    c = tmp_path / "c.csv"
    c.write_text("GCP01,DJI_0003_W.JPG,1,2\n\nGCP02,DJI_0003_W.JPG,3,4\n")
    assert [o.gcp for o in read_metashape_markers(c)] == ["GCP01", "GCP02"]
    assert read_metashape_markers(c, pixel_origin="pixel_center")[0].u_px == 1.5
    bad = tmp_path / "bad.csv"
    bad.write_text("marker,image,x,y\nGCP01,DJI_0001_W.JPG,1,2\nGCP02,DJI_0001_W.JPG,1\n")
    with pytest.raises(InputFileError, match="line 3: expected 4 fields"):
        read_metashape_markers(bad)


# ---------------------------------------------------------------------------- ArUco detection
def test_detected_marker_centres_match_the_projected_gcps(world: TwinWorld, tmp_path: Path) -> None:
    from damwatch.synth.render import render_rgb
    from damwatch.synth.twin import _overlay

    content = plan_epoch(world, 0)
    full = PROFILES["tiny"].rgb_camera()
    cam = Intrinsics(320, 240, full.fx, full.fy, 160.0, 120.0, *full.distortion)  # a crop: cheap to render
    names = {m.marker_id: m.name for m in world.markers if m.marker_id != 3}  # id 3 is not a GCP here
    errors = []
    for k, (m, offset) in enumerate(
        zip(
            world.markers[1:5],
            ([4.0, -6.0, 14.0], [-5.0, 3.0, 12.0], [2.0, 7.0, 16.0], [0.0, -9.0, 13.0]),
            strict=True,
        )
    ):
        c = np.asarray(m.center_m) + np.array(offset)
        pose = Pose.from_gimbal(c, *aim(c, np.asarray(m.center_m)), roll_deg=7.0 * k)
        img = render_rgb(
            content.scene, cam, pose, albedo_override=_overlay(world, content), supersample=2
        ).image
        path = tmp_path / f"IMG_{k}.png"
        cv2.imwrite(str(path), img[:, :, ::-1])
        found = detect_markers(img, names=names, image_name=path.name)
        again = detect_markers(path, names=names)  # the same image, decoded from the file
        assert [o.gcp for o in again] == [o.gcp for o in found] and all(o.image == path.name for o in again)
        for a, b in zip(again, found, strict=True):
            assert abs(a.u_px - b.u_px) + abs(a.v_px - b.v_px) < 0.05
        assert m.marker_id == 3 or m.name in {o.gcp for o in found}
        assert "GCP04" not in {o.gcp for o in found}
        for o in found:
            truth = next(g for g in world.markers if g.name == o.gcp)
            uv, _, _ = project(cam, pose, np.asarray(truth.center_m)[None, :])
            errors.append(float(np.hypot(o.u_px - uv[0, 0], o.v_px - uv[0, 1])))
    assert len(errors) >= 3 and max(errors) < 0.5
    (tmp_path / "broken.jpg").write_bytes(b"\xff\xd8 not really")
    obs, skipped = detect_in_folder(tmp_path, names=names)
    assert {o.image for o in obs} == {"IMG_0.png", "IMG_1.png", "IMG_3.png"}  # IMG_2 shows GCP04 only
    assert [Path(s.source).name for s in skipped] == ["broken.jpg"] and "JPEG" in skipped[0].reason


def test_gcp_files_a_run_leaves_out_are_named_with_why(tmp_path: Path) -> None:
    from damwatch.dataset import EpochData
    from damwatch.sfm.observations import unused_gcp_files

    epoch = EpochData(tmp_path)
    assert unused_gcp_files(epoch, "detect", gcp_file=None, use_gcps=True) == []  # none there
    epoch.gcp_list.write_text("WGS84 UTM 48N\n")
    coords = tmp_path / "gcps.csv"
    (line,) = unused_gcp_files(epoch, "detect", gcp_file=None, use_gcps=True)
    assert line.startswith(f"{epoch.gcp_list} (ODM's GCP list) was found but not used: no GCP coordinates")
    (line,) = unused_gcp_files(epoch, "detect", gcp_file=coords, use_gcps=True)
    assert "observations is 'detect'" in line and "set it to odm" in line
    assert unused_gcp_files(epoch, "odm", gcp_file=coords, use_gcps=True) == []  # used
    (line,) = unused_gcp_files(epoch, "odm", gcp_file=coords, use_gcps=False)
    assert line.endswith("not used: --no-gcps was given")
    epoch.metashape_markers.write_text("marker,image,x,y\n")
    found = unused_gcp_files(epoch, "odm", gcp_file=coords, use_gcps=True)
    assert found == [
        f"{epoch.metashape_markers} (Metashape's marker projections) was found but not used: "
        "sfm.registration.observations is 'odm' (ODM's gcp_list.txt); "
        "set it to metashape to take the GCPs' image positions from this file"
    ]
