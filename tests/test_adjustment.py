"""The shared adjustment statistics: σ₀ unbiased, snooping at its nominal rate, gross errors, the similarity.

Every test is seeded; the tolerances follow from the number of draws (see each comment)
and are set at about 4 standard deviations of the estimate (two-sided, ~6e-5), or at a
two-sided 99.9 % binomial acceptance region for rates.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from scipy.stats import binom, chi2, t

from damwatch.adjustment import (
    deleted_residuals,
    fit_similarity,
    k_sigma_alpha,
    mahalanobis,
    redundancy_numbers,
    sigma0,
    sigma0_planar_vertical,
    snoop,
    snooping_limit,
)
from damwatch.errors import DamwatchError, DegenerateGeometryError
from damwatch.params import TransformParams
from damwatch.projection import Projection
from damwatch.sfm.gcps import GroundControl
from damwatch.sfm.register import RegisterOptions, TriangulatedGcp, register
from damwatch.synth import pairs_from_local, true_transform
from damwatch.transform import ControlPairs, fit_transform
from damwatch.transform import fit as fit_module

Z = 4.0  # tolerance in standard deviations of the tested mean


def _mean_sigma2_tolerance(redundancy: float, draws: int) -> float:
    """Relative tolerance on the mean of σ̂₀²/σ² over independent draws.

    σ̂₀² r / σ² ~ χ²_r for Gaussian noise (linear or linearised model), so
    var(σ̂₀²/σ²) = 2 / r and the mean of N draws has the standard deviation √(2 / (r N)).
    For a group of the observations (r its share of the redundancy) the variance is
    2 tr(M²) / r² with M the group's block of the residual projector, and tr(M²) ≤ tr(M) = r,
    so the same bound holds.
    """
    return Z * math.sqrt(2.0 / (redundancy * draws))


def _acceptance(n_tests: int, rate: float) -> tuple[float, float]:
    """Two-sided 99.9 % acceptance region of the count of false alarms among independent tests."""
    return float(binom.ppf(0.0005, n_tests, rate)), float(binom.isf(0.0005, n_tests, rate))


def _similarity_design(points: np.ndarray) -> np.ndarray:
    """Linearised 7-parameter similarity at points y (n, 3): ∂y/∂(ω, ln s, t), shape (3n, 7).

    A small rotation ω turns y by ω × y = −[y]× ω; the scale adds y; the shift adds I.
    """
    rows = []
    for y in points:
        cross = np.array([[0.0, -y[2], y[1]], [y[2], 0.0, -y[0]], [-y[1], y[0], 0.0]])
        rows.append(np.hstack([-cross, y[:, None], np.eye(3)]))
    return np.vstack(rows)


def _crest(rng: np.random.Generator, n: int) -> np.ndarray:
    """A flat crest-like layout, local metres: 60 m along X, ±3 m across, 1 m of relief."""
    return np.column_stack([np.linspace(0.0, 60.0, n), rng.uniform(-3, 3, n), rng.uniform(0, 1, n)])


def _similarity_test(model: np.ndarray, dst: np.ndarray, sigma: float) -> Callable[[np.ndarray, int], float]:
    """Baarda's test of point j against the similarity of the points ``fit_idx`` (σ known, χ²₃)."""

    def statistic(fit_idx: np.ndarray, j: int) -> float:
        fit = fit_similarity(model[fit_idx], dst[fit_idx])
        centre = dst[fit_idx].mean(axis=0)
        jac = _similarity_design(dst[fit_idx] - centre)
        jx = _similarity_design((dst[j] - centre)[None, :])
        cov = sigma**2 * (np.eye(3) + jx @ np.linalg.inv(jac.T @ jac) @ jx.T)
        e = fit.apply(model[j][None, :])[0] - dst[j]
        return mahalanobis(e, cov) / snooping_limit(3.5, 3)

    return statistic


# ============================================================================ σ₀
def test_sigma0_is_unbiased_for_a_linear_model_and_for_groups_of_it() -> None:
    rng = np.random.default_rng(1)
    m, p, sigma, draws = 12, 4, 0.02, 4000
    design = rng.normal(size=(m, p))
    r = redundancy_numbers(design)
    assert r.sum() == pytest.approx(m - p, abs=1e-9)
    noise = rng.normal(0.0, sigma, (draws, m))
    coef = np.linalg.lstsq(design, noise.T, rcond=None)[0]
    v = (design @ coef).T - noise
    s2_all = np.array([sigma0(vi, r)[0] ** 2 for vi in v])
    assert s2_all.mean() / sigma**2 == pytest.approx(1.0, abs=_mean_sigma2_tolerance(m - p, draws))
    group = slice(0, 5)  # any subset of the observations, by its redundancy share
    s2_group = np.array([sigma0(vi[group], r[group])[0] ** 2 for vi in v])
    tol = _mean_sigma2_tolerance(float(r[group].sum()), draws)
    assert s2_group.mean() / sigma**2 == pytest.approx(1.0, abs=tol)
    # no redundancy, no σ₀
    assert math.isnan(sigma0(np.zeros(3), np.zeros(3))[0])


def test_sigma0_of_a_similarity_has_redundancy_3n_minus_7_shared_by_the_geometry() -> None:
    """Flat layout (a crest): the tilts fall on Z, so Z has ~n − 3 of the 3n − 7, not a third."""
    rng = np.random.default_rng(2)
    n, sigma, draws = 5, 0.01, 3000
    truth_r = Rotation.from_rotvec([0.2, -0.1, 0.9]).as_matrix()
    local = _crest(rng, n)
    model = (local - np.array([10.0, -4.0, 2.0])) @ truth_r / 0.5  # local = 0.5 R model + t
    red = redundancy_numbers(_similarity_design(local - local.mean(axis=0))).reshape(n, 3)
    assert red.sum() == pytest.approx(3 * n - 7, abs=1e-9)
    r_planar, r_vertical = float(red[:, :2].sum()), float(red[:, 2].sum())
    assert r_vertical == pytest.approx(n - 3, abs=0.1)
    pooled, planar, vertical = [], [], []
    for _ in range(draws):
        dst = local + rng.normal(0.0, sigma, (n, 3))
        v = fit_similarity(model, dst).apply(model) - dst
        pooled.append(sigma0(v, red)[0] ** 2)
        (sp, _), (sz, _) = sigma0_planar_vertical(v, red)
        planar.append(sp**2)
        vertical.append(sz**2)
    assert np.mean(pooled) / sigma**2 == pytest.approx(1.0, abs=_mean_sigma2_tolerance(3 * n - 7, draws))
    assert np.mean(planar) / sigma**2 == pytest.approx(1.0, abs=_mean_sigma2_tolerance(r_planar, draws))
    tol_z = _mean_sigma2_tolerance(r_vertical, draws)
    assert np.mean(vertical) / sigma**2 == pytest.approx(1.0, abs=tol_z)
    # a fixed 2 : 1 split of 3n − 7 (the registration's former σ₀) is biased here beyond that tolerance
    fixed_split = np.mean(vertical) * r_vertical / ((3 * n - 7) / 3)
    assert abs(fixed_split / sigma**2 - 1.0) > tol_z


def test_registration_sigma0_is_unbiased_on_simulated_noise() -> None:
    """Through :func:`register`: GCPs on a crest with isotropic σ on their local coordinates."""
    rng = np.random.default_rng(3)
    n, sigma, draws = 8, 0.01, 60
    local = _crest(rng, n)
    red = redundancy_numbers(_similarity_design(local - local.mean(axis=0))).reshape(n, 3)
    model = {f"G{i}": TriangulatedGcp(f"G{i}", p, 5, 0.1, 0.2, 30.0) for i, p in enumerate(local / 0.5 + 7.0)}
    opt = RegisterOptions(leave_one_out=False, local_sigma_m=sigma)
    s2 = []
    for _ in range(draws):
        dst = local + rng.normal(0.0, sigma, (n, 3))
        table = [GroundControl(f"G{i}", tuple(p), None, "control") for i, p in enumerate(dst)]
        s2.append(register(model, table, options=opt).report.sigma0_m)
    sp2, sz2 = np.mean(np.square(s2), axis=0) / sigma**2
    assert sp2 == pytest.approx(1.0, abs=_mean_sigma2_tolerance(float(red[:, :2].sum()), draws))
    assert sz2 == pytest.approx(1.0, abs=_mean_sigma2_tolerance(float(red[:, 2].sum()), draws))


def test_plane_anomaly_sigma0_is_unbiased_per_component(projection: Projection) -> None:
    """Through :func:`fit_transform`: planar redundancy 2n − 5, vertical n − 3 (height order 1)."""
    truth = true_transform(projection)
    n, sigma, draws = 14, (0.01, 0.015), 60
    rng = np.random.default_rng(4)
    local = np.column_stack([rng.uniform(-200, 200, n), rng.uniform(-150, 150, n), rng.uniform(290, 450, n)])
    params = TransformParams(height_order=1, leave_one_out=False)
    s2 = []
    for _ in range(draws):
        pairs = pairs_from_local(
            truth, local, names=[f"C{i}" for i in range(n)], role="control", rng=rng,
            noise_planar_m=sigma[0], noise_vertical_m=sigma[1],
        )  # fmt: skip
        s2.append(fit_transform(pairs, projection, params).report.sigma0_m)
    sp2, sz2 = np.mean(np.square(s2), axis=0)
    assert sp2 / sigma[0] ** 2 == pytest.approx(1.0, abs=_mean_sigma2_tolerance(2 * n - 5, draws))
    assert sz2 / sigma[1] ** 2 == pytest.approx(1.0, abs=_mean_sigma2_tolerance(n - 3, draws))


# ============================================================================ outlier tests
def test_snooping_limits() -> None:
    alpha = k_sigma_alpha(3.5)
    assert alpha == pytest.approx(4.65e-4, rel=1e-2)
    assert snooping_limit(3.5, 1) == 3.5
    assert snooping_limit(3.5, 3) == pytest.approx(math.sqrt(chi2.isf(alpha, 3)))
    assert snooping_limit(3.5, 1, 7) == pytest.approx(t.isf(alpha / 2, 7))
    # an estimated σ widens the limit, less so the more it is determined
    assert snooping_limit(3.5, 2, 5) > snooping_limit(3.5, 2, 50) > snooping_limit(3.5, 2)
    assert snooping_limit(3.5, 2, 1e8) == pytest.approx(snooping_limit(3.5, 2), rel=1e-5)
    with pytest.raises(ValueError, match="sigma_dof"):
        snooping_limit(3.5, 1, 0)


@pytest.mark.parametrize("dim", [1, 2])
def test_deleted_residual_false_alarm_rate_is_nominal(dim: int) -> None:
    """One test per draw (independent draws: the count is binomial), of a high-leverage point.

    A linear model with points of ``dim`` components: the point is left out, the others
    fitted, its predicted residual tested with the σ of that fit (F limit). With the χ²
    limit of a known σ instead, the rate is far above nominal: the former bug of the
    transform fit, caught by the same region.
    """
    rng = np.random.default_rng(10 + dim)
    n_points, p, k, draws = 10, 4, 2.5, 20000
    design = rng.normal(size=(n_points * dim, p))
    design[:dim] *= 3.0  # the tested point has high leverage
    rows = np.arange(n_points * dim) >= dim
    noise = rng.normal(size=(draws, n_points * dim))
    others = design[rows]
    coef = np.linalg.lstsq(others, noise[:, rows].T, rcond=None)[0]
    dof = int(rows.sum()) - p
    s2 = ((others @ coef - noise[:, rows].T) ** 2).sum(axis=0) / dof
    e = (design[:dim] @ coef).T - noise[:, :dim]  # (draws, dim)
    unit = np.eye(dim) + design[:dim] @ np.linalg.inv(others.T @ others) @ design[:dim].T
    stat = np.array([mahalanobis(ei, unit * s) for ei, s in zip(e, s2, strict=True)])
    lo, hi = _acceptance(draws, k_sigma_alpha(k))
    assert lo <= (stat > snooping_limit(k, dim, dof)).sum() <= hi
    assert (stat > snooping_limit(k, dim)).sum() > hi  # the normal/χ² limit with an estimated σ


def test_transform_fit_snooping_false_alarm_rate_is_nominal(projection: Projection) -> None:
    """The transform fit's own deleted-residual test (planar and vertical: two tests per pair).

    Eight pairs on a crest, clean; one pair tested per draw, so draws are independent and
    the count of pairs failing either test is binomial with rate 1 − (1 − α)².
    """
    truth = true_transform(projection)
    rng = np.random.default_rng(20)
    x = np.linspace(-37, 37, 4)
    local = np.column_stack([np.concatenate([x, x]), np.repeat([-2.5, 2.5], 4), np.full(8, 300.0)])
    params = TransformParams(height_order=1, outlier_k=2.5, min_sigma_m=1e-6)
    fitter = fit_module._FITTERS["four_param"]
    draws, failed = 400, 0
    for d in range(draws):
        pairs = pairs_from_local(
            truth, local, names=[f"C{i}" for i in range(8)], role="control", rng=rng,
            noise_planar_m=0.01, noise_vertical_m=0.015,
        )  # fmt: skip
        j = d % 8
        tested = fit_module._deleted_residual(
            pairs, np.delete(np.arange(8), j), j, projection, params, fitter
        )
        assert tested is not None
        failed += tested[1] > 1.0
    alpha = k_sigma_alpha(2.5)
    lo, hi = _acceptance(draws, 1 - (1 - alpha) ** 2)
    assert lo <= failed <= hi


# ============================================================================ gross errors
def test_snooping_finds_a_10_sigma_error_in_a_similarity() -> None:
    """Adjustment level: 10 points, σ known, one moved by 10σ: exactly that one goes."""
    sigma, n = 0.01, 10
    for seed in range(10):
        rng = np.random.default_rng(30 + seed)
        local = np.column_stack([rng.uniform(0, 80, n), rng.uniform(-20, 20, n), rng.uniform(0, 30, n)])
        model = local @ Rotation.random(random_state=seed).as_matrix() * 2.0
        dst = local + rng.normal(0.0, sigma, (n, 3))
        bad = int(rng.integers(n))
        direction = rng.normal(size=3)
        dst[bad] += 10 * sigma * direction / np.linalg.norm(direction)

        statistic = _similarity_test(model, dst, sigma)
        keep = snoop(n, statistic, min_kept=3)
        assert np.flatnonzero(~keep).tolist() == [bad], seed
        # readmission does not bring it back
        assert np.flatnonzero(~snoop(n, statistic, min_kept=3, readmit=True)).tolist() == [bad], seed


def test_a_10_sigma_error_is_found_by_the_transform_fit_and_the_registration(projection: Projection) -> None:
    truth = true_transform(projection)
    sigma = (0.01, 0.015)
    for seed in range(3):
        rng = np.random.default_rng(40 + seed)
        local = np.column_stack(
            [rng.uniform(-200, 200, 14), rng.uniform(-150, 150, 14), rng.uniform(290, 450, 14)]
        )
        pairs = pairs_from_local(
            truth, local, names=[f"C{i}" for i in range(14)], role="control", rng=rng,
            noise_planar_m=sigma[0], noise_vertical_m=sigma[1],
        )  # fmt: skip
        bad = int(rng.integers(14))
        moved = pairs.local_m.copy()
        moved[bad, 2] += 10 * sigma[1]
        moved_pairs = ControlPairs(
            pairs.name, pairs.lat_deg, pairs.lon_deg, pairs.h_ellps_m, moved, pairs.role
        )
        fit = fit_transform(moved_pairs, projection, TransformParams(height_order=1, leave_one_out=False))
        assert fit.report.outliers == [f"C{bad}"], seed

        gcps = _crest(rng, 8)
        model = {f"G{i}": TriangulatedGcp(f"G{i}", p, 5, 0.1, 0.2, 30.0) for i, p in enumerate(gcps * 3.0)}
        dst = gcps + rng.normal(0.0, sigma[0], (8, 3))
        g_bad = int(rng.integers(8))
        direction = rng.normal(size=3)
        dst[g_bad] += 10 * sigma[0] * direction / np.linalg.norm(direction)
        table = [GroundControl(f"G{i}", tuple(p), None, "control") for i, p in enumerate(dst)]
        reg = register(model, table, options=RegisterOptions(leave_one_out=False, local_sigma_m=sigma[0]))
        assert reg.flagged == (f"G{g_bad}",), seed


# ============================================================================ leave-one-out
def test_closed_form_deleted_residuals_equal_refits() -> None:
    rng = np.random.default_rng(50)
    design, y = rng.normal(size=(9, 3)), rng.normal(size=9)
    refit = []
    for i in range(9):
        keep = np.arange(9) != i
        coef = np.linalg.lstsq(design[keep], y[keep], rcond=None)[0]
        refit.append(design[i] @ coef - y[i])
    np.testing.assert_allclose(deleted_residuals(design, y), refit, rtol=1e-10, atol=1e-12)


# ============================================================================ the similarity
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    dim=st.sampled_from([2, 3]),
    n=st.integers(3, 30),
    log_scale=st.floats(-3, 3),
    reflect=st.booleans(),
)
def test_similarity_round_trip_without_noise(
    seed: int, dim: int, n: int, log_scale: float, reflect: bool
) -> None:
    assume(n > dim or not reflect)  # d points span d − 1 dimensions: their mirror image fits too
    rng = np.random.default_rng(seed)
    if dim == 3:
        rot = Rotation.random(random_state=seed).as_matrix()
    else:
        a = rng.uniform(-math.pi, math.pi)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    if reflect:
        rot = rot @ np.diag([1.0] * (dim - 1) + [-1.0])
    scale = math.exp(log_scale)
    shift = rng.uniform(-1e4, 1e4, dim)
    src = rng.normal(0.0, 50.0, (n, dim)) + rng.uniform(-1e3, 1e3, dim)
    dst = scale * src @ rot.T + shift
    fit = fit_similarity(src, dst, allow_reflection=True)
    assert fit.reflected == reflect
    np.testing.assert_allclose(fit.rotation, rot, atol=1e-9)
    assert fit.scale == pytest.approx(scale, rel=1e-9)
    np.testing.assert_allclose(fit.apply(src), dst, rtol=0, atol=1e-9 * np.abs(dst).max())
    if not reflect:
        proper = fit_similarity(src, dst)
        np.testing.assert_allclose(proper.rotation, rot, atol=1e-9)
    else:
        # a proper rotation cannot fit a mirror image: the best one leaves residuals
        proper = fit_similarity(src, dst)
        assert np.linalg.det(proper.rotation) == pytest.approx(1.0)
        assert np.abs(proper.apply(src) - dst).max() > 1e-3


@pytest.mark.parametrize(
    ("src", "match"),
    [
        (np.array([[0.0, 0, 0], [1, 1, 1]]), "at least 3 points; got 2"),
        (np.array([[0.0, 0, 0], [1, 2, 3], [2, 4, 6], [3, 6, 9]]), "on a line"),
        (np.array([[5.0, 5.0], [5.0, 5.0], [5.0, 5.0]]), "at one place"),
        (np.zeros((4, 1)), "d >= 2"),
    ],
)
def test_degenerate_similarity_inputs_are_refused(src: np.ndarray, match: str) -> None:
    with pytest.raises(DegenerateGeometryError, match=match) as info:
        fit_similarity(src, src * 2.0 + 1.0)
    assert isinstance(info.value, DamwatchError)


def test_one_mad_to_sigma_for_every_stage() -> None:
    """The GCP snooping, the surface's spread and the seepage criterion scale a MAD by the
    same constant, 1 / Φ⁻¹(3/4) (two of them once used 1.4826)."""
    from scipy.stats import norm

    import damwatch.adjustment
    import damwatch.localise.surface
    import damwatch.thermal.criterion
    from damwatch.robust import MAD_TO_SIGMA

    assert abs(MAD_TO_SIGMA * norm.ppf(0.75) - 1.0) < 1e-15
    for module in (damwatch.adjustment, damwatch.localise.surface, damwatch.thermal.criterion):
        assert module.MAD_TO_SIGMA is MAD_TO_SIGMA, module.__name__
