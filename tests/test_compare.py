"""damwatch.compare: readers, preparation, the three distances, statistics, M3C2 and the epoch change."""

from __future__ import annotations

import math
from pathlib import Path

import laspy
import numpy as np
import open3d as o3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from damwatch.clouds import io as cio
from damwatch.clouds.io import Cloud, read_cloud, voxel_subsample, write_scalar_ply
from damwatch.compare.distances import c2c, local_normals, m3c2, signed_distance
from damwatch.compare.pipeline import compare_clouds, epoch_change, significant_areas
from damwatch.compare.prepare import (
    REGIONS,
    FrameMismatchError,
    check_same_frame,
    prepare_cloud,
    region_labels,
    statistical_outliers,
    vegetation_mask,
)
from damwatch.compare.stats import summary
from damwatch.errors import DamwatchError, InputFileError
from damwatch.params import CompareParams

OFFSET = np.array([1000.0, 2000.0, 300.0])  # a dam frame's typical distance from the origin


def plane(n: int, seed: int, *, slope: tuple[float, float] = (0.0, 0.0), size: float = 20.0) -> np.ndarray:
    """Random points on the plane z = sx·x + sy·y (+ OFFSET), shape (n, 3)."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(0, size, n), rng.uniform(0, size, n)
    return np.column_stack([x, y, slope[0] * x + slope[1] * y]) + OFFSET


def unit_normal(slope: tuple[float, float]) -> np.ndarray:
    n = np.array([-slope[0], -slope[1], 1.0])
    return n / np.linalg.norm(n)


def interior(points: np.ndarray, margin: float = 2.0, size: float = 20.0) -> np.ndarray:
    """Points away from the patch's edges (where the nearest neighbour may lie off the shift)."""
    local = points - OFFSET
    return (
        (local[:, 0] > margin)
        & (local[:, 0] < size - margin)
        & (local[:, 1] > margin)
        & (local[:, 1] < size - margin)
    )


PARAMS = CompareParams(sor_k=0, vegetation="none", normal_radii_m=(1.0,), core_spacing_m=1.0)


# ---------------------------------------------------------------------- distances
def test_a_cloud_against_itself_is_zero() -> None:
    pts = plane(8000, 1, slope=(0.3, -0.1))
    d, i = c2c(pts, pts)
    assert np.all(d == 0) and np.array_equal(i, np.arange(len(pts)))
    signed, unsigned = signed_distance(pts, pts, normal_k=12)
    assert np.all(signed == 0) and np.all(unsigned == 0)
    r = m3c2(pts, pts, pts[::40], normal_radii_m=(1.0,), cylinder_radius_m=0.5, max_distance_m=1.0)
    assert np.nanmax(np.abs(r.distance_m)) < 1e-9 and not r.significant.any()
    s = summary(signed)
    assert (
        s["n_points"] == len(pts) and s["rms_m"] == 0 and s["p95_m"] == 0 and s["share_within_0.10_m"] == 1.0
    )
    result = compare_clouds(
        Cloud(pts, np.zeros((0, 3), np.uint8), "a", len(pts)),
        Cloud(pts, np.zeros((0, 3), np.uint8), "a", len(pts)),
        PARAMS,
        footprint=None,
        regions={},
    )
    doc = result.document()
    for key in ("c2c", "signed", "m3c2"):
        assert doc[key]["overall"]["median_m"] == pytest.approx(0.0, abs=1e-9)
        assert doc[key]["overall"]["share_within_0.10_m"] == 1.0


@settings(max_examples=12, deadline=None)
@given(
    shift=st.floats(-0.4, 0.4).filter(lambda v: abs(v) > 1e-3),
    sx=st.floats(-0.5, 0.5),
    sy=st.floats(-0.5, 0.5),
    seed=st.integers(0, 1000),
)
def test_a_copy_shifted_along_the_normal_gives_that_distance_signed(
    shift: float, sx: float, sy: float, seed: int
) -> None:
    ref = plane(6000, seed, slope=(sx, sy))
    moved = plane(3000, seed + 1, slope=(sx, sy)) + shift * unit_normal((sx, sy))
    keep = interior(moved)
    signed, unsigned = signed_distance(ref, moved, normal_k=12)
    np.testing.assert_allclose(signed[keep], shift, atol=1e-6)
    # unsigned C2C is at least the shift (the nearest point also lies off along the plane)
    assert np.all(unsigned[keep] >= abs(shift) - 1e-9)
    # py4dgeo's cylinder search misses exactly coplanar points at some max_distance values
    # (all NaN on a perfect plane), and now and then a point near the axis (a cylinder with
    # 0 or 1 points: NaN); 10 µm of noise is enough to sample the cylinders
    rng = np.random.default_rng(seed)
    ref_n, moved_n = ref + rng.normal(0, 1e-5, ref.shape), moved + rng.normal(0, 1e-5, moved.shape)
    core = moved_n[keep][::30]
    r = m3c2(ref_n, moved_n, core, normal_radii_m=(1.0,), cylinder_radius_m=0.5, max_distance_m=1.0)
    finite = np.isfinite(r.distance_m) & np.isfinite(r.lod_m)
    assert finite.mean() > 0.9
    np.testing.assert_allclose(r.distance_m[finite], shift, atol=1e-4)  # 10 × the noise
    assert r.significant[finite].all()


def test_normals_point_up_and_are_unit() -> None:
    pts = plane(3000, 2, slope=(0.4, 0.2))
    n = local_normals(pts, k=10)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    assert np.all(n[:, 2] > 0)
    np.testing.assert_allclose(n, np.broadcast_to(unit_normal((0.4, 0.2)), n.shape), atol=1e-6)


def test_a_noisy_plane_gives_the_expected_statistics() -> None:
    sigma, n = 0.04, 40_000
    rng = np.random.default_rng(7)
    ref = plane(200_000, 3, size=30.0)
    noisy = plane(n, 4, size=30.0)
    noisy[:, 2] += rng.normal(0.0, sigma, n)
    signed, _ = signed_distance(ref, noisy, normal_k=12)
    s = summary(signed[interior(noisy, size=30.0)])
    m = s["n_points"]
    se = sigma / math.sqrt(m)
    assert abs(s["mean_m"]) < 4 * se and abs(s["median_m"]) < 5 * 1.25 * se
    assert s["std_m"] == pytest.approx(sigma, rel=4 / math.sqrt(2 * m) + 0.01)
    assert s["rms_m"] == pytest.approx(sigma, rel=4 / math.sqrt(2 * m) + 0.01)
    assert s["p95_m"] == pytest.approx(1.959964 * sigma, rel=0.03)
    for t in (0.05, 0.10, 0.20):
        p = 2 * sps.norm.cdf(t / sigma) - 1
        assert s[f"share_within_{t:.2f}_m"] == pytest.approx(p, abs=4 * math.sqrt(p * (1 - p) / m) + 0.005)


def test_summary_matches_numpy_and_handles_nan_and_empty() -> None:
    d = np.array([0.01, -0.03, 0.12, np.nan, 0.25, -0.06])
    s = summary(d)
    f = d[np.isfinite(d)]
    assert s["n_points"] == 5 and s["n_nan"] == 1
    assert s["mean_m"] == pytest.approx(f.mean()) and s["median_m"] == pytest.approx(np.median(f))
    assert s["rms_m"] == pytest.approx(math.sqrt(np.mean(f**2))) and s["std_m"] == pytest.approx(
        f.std(ddof=1)
    )
    assert s["p95_m"] == pytest.approx(np.percentile(np.abs(f), 95))
    assert s["share_within_0.05_m"] == pytest.approx(0.4) and s["share_within_0.10_m"] == pytest.approx(0.6)
    assert s["share_within_0.20_m"] == pytest.approx(0.8)
    empty = summary(np.array([np.nan]))
    assert empty["n_points"] == 0 and math.isnan(empty["median_m"])


def test_our_m3c2_equals_py4dgeo_called_directly() -> None:
    import py4dgeo

    rng = np.random.default_rng(11)
    ref = plane(20_000, 5, slope=(0.2, 0.1))
    ref[:, 2] += rng.normal(0, 0.01, len(ref))
    cmp_ = plane(20_000, 6, slope=(0.2, 0.1))
    cmp_[:, 2] += rng.normal(0, 0.01, len(cmp_)) + 0.03 * np.sin((cmp_[:, 0] - OFFSET[0]) / 3)
    core = cmp_[::97]
    ours = m3c2(
        ref,
        cmp_,
        core,
        normal_radii_m=(0.5, 1.0),
        cylinder_radius_m=0.6,
        max_distance_m=1.5,
        registration_error_m=0.01,
    )
    shift = np.round(ref.mean(axis=0), 0)
    algo = py4dgeo.M3C2(
        epochs=(py4dgeo.Epoch(ref - shift), py4dgeo.Epoch(cmp_ - shift)),
        corepoints=core - shift,
        normal_radii=[0.5, 1.0],
        cyl_radius=0.6,
        max_distance=1.5,
        registration_error=0.01,
    )
    d, u = algo.run()
    np.testing.assert_array_equal(ours.distance_m, d)
    np.testing.assert_array_equal(ours.lod_m, u["lodetection"])
    np.testing.assert_array_equal(ours.n_compared, u["num_samples2"])
    assert np.isfinite(d).mean() > 0.9 and np.nanstd(d) > 0.01  # a non-trivial case


# ---------------------------------------------------------------------- preparation
def test_frame_check_refuses_clouds_kilometres_apart() -> None:
    pts = plane(500, 1)
    assert check_same_frame(pts, pts + np.array([3.0, 0, 0]), max_offset_m=250.0) == pytest.approx(3.0)
    with pytest.raises(FrameMismatchError, match=r"lies 3\.\d\d km from") as info:
        check_same_frame(pts, pts + np.array([3000.0, 400.0, 0.0]), max_offset_m=250.0)
    assert "\n" not in str(info.value)
    with pytest.raises(DamwatchError, match="holds no points"):
        check_same_frame(np.zeros((0, 3)), pts, max_offset_m=250.0)


def test_preparation_counts_each_step() -> None:
    pts = plane(5000, 2)
    far = OFFSET + np.array([10.0, 10.0, 30.0])
    tree = plane(300, 9, size=3.0) + np.array([8.0, 8.0, 2.5])  # a crown 2.5 m above the ground
    outside = plane(400, 3) + np.array([100.0, 0.0, 0.0])
    cloud = np.vstack([pts, far[None, :], tree, outside])
    footprint = [
        (OFFSET[0], OFFSET[1]),
        (OFFSET[0] + 20, OFFSET[1]),
        (OFFSET[0] + 20, OFFSET[1] + 20),
        (OFFSET[0], OFFSET[1] + 20),
    ]
    p = prepare_cloud(
        cloud,
        np.zeros((0, 3), np.uint8),
        footprint=footprint,
        sor_k=8,
        sor_std_ratio=3.0,
        vegetation="height",
        vegetation_options={
            "max_height_m": 0.5,
            "cell_m": 1.0,
            "ground_percentile": 10.0,
            "excess_green_min": 0.1,
        },
        label="test",
    )
    assert p.counts["read"] == len(cloud) and p.counts["cropped"] == 400
    assert p.counts["outliers"] >= 1 and p.counts["vegetation"] >= 290
    assert p.counts["kept"] == len(cloud) - 400 - p.counts["outliers"] - p.counts["vegetation"]
    assert np.max(p.points_m[:, 2]) < OFFSET[2] + 0.5
    assert p.counts["kept"] > 4900  # the ground stays
    with pytest.raises(DamwatchError, match=r"no point is left after the cropped step.*--no-crop"):
        prepare_cloud(
            outside,
            np.zeros((0, 3), np.uint8),
            footprint=footprint,
            sor_k=0,
            sor_std_ratio=3.0,
            vegetation="none",
            vegetation_options={},
            label="cloud X",
        )


def test_outliers_and_colour_vegetation() -> None:
    pts = plane(3000, 4)
    cloud = np.vstack([pts, OFFSET + np.array([5.0, 5.0, 8.0]), OFFSET + np.array([15.0, 2.0, -6.0])])
    out = statistical_outliers(cloud, k=8, std_ratio=3.0)
    assert out[-2:].all() and out[:-2].mean() < 0.01
    colours = np.array([[120, 200, 60], [128, 128, 128], [200, 90, 60]], dtype=np.uint8)
    mask = vegetation_mask(
        cloud[:3],
        colours,
        method="colour",
        max_height_m=0.5,
        cell_m=1.0,
        ground_percentile=10.0,
        excess_green_min=0.1,
    )
    assert mask.tolist() == [True, False, False]


def test_region_labels_take_the_first_region_and_the_rest_is_surroundings() -> None:
    pts = np.array([[0.0, 0.0, 0.0], [0.0, -5.0, 0.0], [0.0, 5.0, 0.0], [0.0, 50.0, 0.0]])
    regions = {
        "crest": [(-10.0, -2.5), (10.0, -2.5), (10.0, 2.5), (-10.0, 2.5)],
        "upstream_slope": [(-10.0, -20.0), (10.0, -20.0), (10.0, -2.5), (-10.0, -2.5)],
        "downstream_slope": [(-10.0, 2.5), (10.0, 2.5), (10.0, 20.0), (-10.0, 20.0)],
    }
    assert [REGIONS[k] for k in region_labels(pts, regions)] == [
        "crest",
        "upstream_slope",
        "downstream_slope",
        "surroundings",
    ]


# ---------------------------------------------------------------------- files
def _write_las(path: Path, pts: np.ndarray) -> None:
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.full(3, 0.001)
    header.offsets = np.floor(pts.min(axis=0))
    las = laspy.LasData(header)
    las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
    las.write(str(path))


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".xyz", ".csv", ".las", ".laz"])
def test_every_format_reads_back_the_same_points(tmp_path: Path, suffix: str) -> None:
    pts = np.round(plane(400, 8), 3)
    path = tmp_path / f"cloud{suffix}"
    if suffix in (".las", ".laz"):
        _write_las(path, pts)
    elif suffix == ".csv":
        path.write_text("X,Y,Z,intensity\n" + "".join(f"{x:.3f},{y:.3f},{z:.3f},7\n" for x, y, z in pts))
    elif suffix == ".xyz":
        np.savetxt(path, pts, fmt="%.3f")
    else:
        pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts, o3d.core.float64))
        assert o3d.t.io.write_point_cloud(str(path), pc)
    cloud = read_cloud(path)
    assert len(cloud) == 400 and cloud.n_read == 400 and cloud.source == str(path)
    np.testing.assert_allclose(cloud.points_m, pts, atol=6e-4)


def test_las_read_in_chunks_thins_like_the_whole(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pts = np.round(plane(5000, 12), 3)
    path = tmp_path / "scan.laz"
    _write_las(path, pts)
    whole = read_cloud(path, voxel_m=0.5)
    monkeypatch.setattr(cio, "LAS_CHUNK_POINTS", 700)
    chunked = read_cloud(path, voxel_m=0.5)
    assert chunked.n_read == 5000 and len(chunked) == len(whole) < 5000
    keys = {tuple(k) for k in np.floor(chunked.points_m / 0.5).astype(int).tolist()}
    assert len(keys) == len(chunked)  # one point per voxel, none lost
    np.testing.assert_array_equal(voxel_subsample(chunked.points_m, 0.5), np.arange(len(chunked)))


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("empty.xyz", "", "holds no points"),
        ("empty.csv", "X,Y,Z\n", "holds no points"),
        ("nan.xyz", "1 2 3\nnan 5 6\n7 8 9\n", "non-finite coordinate.*point 1"),
        ("nan.csv", "X,Y,Z\n1,2,3\n4,inf,6\n", "non-finite coordinate"),
        ("words.csv", "X,Y,Z\n1,2,3\nfoo,bar,baz\n", "line 3"),
        (
            "mesh.ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
            "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
            "is a mesh",
        ),
        ("cloud.e57", "x", "unknown point-cloud type"),
    ],
)
def test_bad_files_give_one_line_errors(tmp_path: Path, name: str, content: str, match: str) -> None:
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(InputFileError, match=match) as info:
        read_cloud(path)
    assert name in str(info.value) and "\n" not in str(info.value)


def test_scalar_ply_reads_back_with_its_fields(tmp_path: Path) -> None:
    pts = plane(50, 1)
    d = np.linspace(-0.2, 0.2, 50)
    d[3] = np.nan
    path = write_scalar_ply(
        tmp_path / "d.ply",
        pts,
        {"signed_m": d, "region": np.zeros(50)},
        colours=cio.diverging_colours(d, 0.2),
    )
    head = path.read_bytes()[:400].decode("ascii", errors="replace")
    assert "property float signed_m" in head and "property uchar red" in head
    pc = o3d.t.io.read_point_cloud(str(path))
    np.testing.assert_allclose(pc.point["positions"].numpy(), pts)
    back = pc.point["signed_m"].numpy().ravel()
    np.testing.assert_allclose(back, d.astype(np.float32), equal_nan=True)
    colours = pc.point["colors"].numpy()
    assert tuple(colours[0]) == (0, 0, 255) and tuple(colours[-1]) == (255, 0, 0)
    with pytest.raises(ValueError, match="shape"):
        write_scalar_ply(tmp_path / "x.ply", pts, {"bad": d[:3]})


# ---------------------------------------------------------------------- epoch change
def test_a_displaced_patch_is_one_significant_area_of_its_size_and_sign() -> None:
    rng = np.random.default_rng(3)
    size = 40.0
    first = plane(60_000, 20, size=size)
    second = plane(60_000, 21, size=size)
    for pts in (first, second):
        pts[:, 2] += rng.normal(0, 0.005, len(pts))
    local = second - OFFSET
    patch = (local[:, 0] > 10) & (local[:, 0] < 20) & (local[:, 1] > 15) & (local[:, 1] < 23)
    second[patch, 2] -= 0.08
    p = CompareParams(
        sor_k=0, vegetation="none", normal_radii_m=(1.0,), cylinder_radius_m=0.5, core_spacing_m=0.5
    )
    empty = np.zeros((0, 3), np.uint8)
    change = epoch_change(
        Cloud(first, empty, "e1", len(first)),
        Cloud(second, empty, "e2", len(second)),
        p,
        footprint=None,
        regions={},
    )
    areas = change.document()["significant_areas"]
    assert len(areas) == 1, areas
    a = areas[0]
    assert a["sign"] == -1 and a["mean_m"] == pytest.approx(-0.08, abs=a["median_lod_m"])
    assert a["area_m2"] == pytest.approx(80.0, rel=0.25)
    x0, x1, y0, _ = a["extent_m"]
    assert 9 < x0 - OFFSET[0] < 11.5 and 18.5 < x1 - OFFSET[0] < 21 and 14 < y0 - OFFSET[1] < 16.5
    core_local = change.m3c2.core_m - OFFSET
    outside = (
        (core_local[:, 0] < 8) | (core_local[:, 0] > 22) | (core_local[:, 1] < 13) | (core_local[:, 1] > 25)
    )
    assert change.m3c2.significant[outside].mean() < 0.08  # 5 % false alarms at 95 %, and edges


def test_significant_areas_of_nothing() -> None:
    pts = plane(200, 1)
    from damwatch.compare.distances import M3c2Result

    r = M3c2Result(
        pts,
        np.full(200, np.nan),
        np.full(200, np.nan),
        np.zeros((200, 3)),
        np.zeros(200, np.int64),
        np.zeros(200, np.int64),
    )
    assert significant_areas(r, np.zeros(200, np.int8), cell_m=1.0, min_area_m2=2.0, min_share=0.5) == []


# ---------------------------------------------------------------------- frames and dam.yaml
def test_prior_frame_back_to_the_projection() -> None:
    from damwatch.compare.georef import prior_to_projected

    rng = np.random.default_rng(5)
    enh = np.column_stack(
        [
            645_300 + rng.uniform(-80, 80, 50),
            3_276_700 + rng.uniform(-80, 80, 50),
            300 + rng.uniform(-20, 40, 50),
        ]
    )
    offset, k = np.array([645_300.0, 3_276_700.0, 300.0]), 0.99974
    prior = np.column_stack([(enh[:, 0] - offset[0]) / k, (enh[:, 1] - offset[1]) / k, enh[:, 2] - offset[2]])
    np.testing.assert_allclose(prior_to_projected(prior, offset, k), enh, atol=1e-8)


def test_dam_yaml_regions_and_the_footprint_fallback(tmp_path: Path) -> None:
    from damwatch.damconfig import load_dam_config
    from damwatch.errors import ConfigError

    path = tmp_path / "dam.yaml"
    path.write_text(
        "name: d\nfence_zones:\n"
        "  - {name: a, rule: warn, polygon: [[0, 0], [10, 0], [10, 5], [0, 5]]}\n"
        "  - {name: b, rule: alarm, polygon: [[0, 5], [10, 5], [10, 9], [0, 9]]}\n"
        "regions:\n  crest: [[0, 4], [10, 4], [10, 6], [0, 6]]\n",
        encoding="utf-8",
    )
    cfg = load_dam_config(path)
    assert set(cfg.regions.polygons()) == {"crest"}
    import shapely

    outline = shapely.Polygon(cfg.footprint_polygon())
    assert outline.area == pytest.approx(90.0) and outline.bounds == (0.0, 0.0, 10.0, 9.0)
    path.write_text("name: d\nregions:\n  ridge: [[0, 4], [10, 4], [10, 6]]\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="ridge"):
        load_dam_config(path)


def test_icp_is_reported_beside_the_comparison_never_instead() -> None:
    rng = np.random.default_rng(9)
    n = 30_000
    x, y = rng.uniform(0, 30, n), rng.uniform(0, 30, n)
    bumpy = np.column_stack([x, y, 0.8 * np.sin(x / 3) + 0.6 * np.cos(y / 4)]) + OFFSET
    x2, y2 = rng.uniform(2, 28, n), rng.uniform(2, 28, n)
    moved = np.column_stack([x2, y2, 0.8 * np.sin(x2 / 3) + 0.6 * np.cos(y2 / 4)]) + OFFSET
    moved += np.array([0.06, -0.04, 0.05])  # a georeferencing error ICP would hide
    empty = np.zeros((0, 3), np.uint8)
    p = PARAMS.model_copy(update={"icp": True, "m3c2": False})
    result = compare_clouds(
        Cloud(moved, empty, "c", n), Cloud(bumpy, empty, "s", n), p, footprint=None, regions={}
    )
    doc = result.document()
    assert doc["signed"]["overall"]["rms_m"] > 0.03  # the error stays in the comparison
    icp = doc["icp"]
    np.testing.assert_allclose(icp["shift_at_centre_m"], [-0.06, 0.04, -0.05], atol=0.01)
    assert icp["signed"]["rms_m"] < 0.01 and icp["rotation_deg"] < 0.05
    assert PARAMS.icp is False and CompareParams().icp is False


def test_a_region_m3c2_cannot_judge_is_warned_about() -> None:
    dense_a, dense_b = plane(40_000, 30), plane(40_000, 31)
    rng = np.random.default_rng(2)  # noise: py4dgeo's cylinders miss exactly coplanar points
    dense_a[:, 2] += rng.normal(0, 0.003, len(dense_a))
    dense_b[:, 2] += rng.normal(0, 0.003, len(dense_b))
    sparse = (dense_a[:, 0] - OFFSET[0]) < 5  # the first 5 m strip: 1 point in 50 kept
    keep = ~sparse | (np.arange(len(dense_a)) % 50 == 0)
    a, b = dense_a[keep], dense_b[keep]
    regions = {
        "crest": [
            (OFFSET[0] - 1, OFFSET[1] - 1),
            (OFFSET[0] + 5, OFFSET[1] - 1),
            (OFFSET[0] + 5, OFFSET[1] + 21),
            (OFFSET[0] - 1, OFFSET[1] + 21),
        ]
    }
    empty = np.zeros((0, 3), np.uint8)
    change = epoch_change(
        Cloud(a, empty, "a", len(a)), Cloud(b, empty, "b", len(b)), PARAMS, footprint=None, regions=regions
    )
    doc = change.document()
    assert (
        doc["m3c2"]["crest"]["share_with_distance"] < 0.5 < doc["m3c2"]["surroundings"]["share_with_distance"]
    )
    assert len(doc["warnings"]) == 1 and "on the crest a distance" in doc["warnings"][0]
    assert "cylinder_radius_m" in doc["warnings"][0]
