"""Least-squares fitting of the transformation models from control pairs.

The fit runs in two passes: a robust pass (Huber or soft-L1, scipy) ranks the control
pairs, data snooping on their deleted residuals finds the outliers, then an ordinary
least-squares pass on the remaining control pairs gives the parameters. Check pairs are
never fitted. Optionally every control pair is also scored leave-one-out. Degenerate
configurations are refused before fitting, with a message that says what to change.

The adjustment statistics — the closed-form similarity that starts the fits, redundancy
numbers and σ₀, the test limits, the snooping loop, closed-form leave-one-out — are
those of :mod:`damwatch.adjustment`, shared with :mod:`damwatch.sfm.register`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from damwatch.adjustment import (
    deleted_residuals,
    fit_similarity,
    mahalanobis,
    principal_spread,
    redundancy_numbers,
    robust_sigma,
    sigma0_planar_vertical,
    snoop,
    snooping_limit,
)
from damwatch.errors import DegenerateGeometryError
from damwatch.params import TransformParams
from damwatch.projection import Projection
from damwatch.transform.models import (
    AnomalySurface,
    Helmert7Transform,
    PlaneAnomalyTransform,
    Transform,
    anomaly_design,
    anomaly_terms,
    plane_matrix,
)
from damwatch.transform.pairs import ControlPairs
from damwatch.transform.report import ResidualReport, build_report

__all__ = ["FitResult", "TransformPrecision", "fit_transform", "minimum_pairs", "select_height_order"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

COLLINEAR_RATIO = 1e-3
"""Points whose minor/major spread ratio is below this lie on a line."""


@dataclass(frozen=True)
class FitResult:
    """A fitted transform with its residual report.

    Attributes
    ----------
    transform : Transform
        Fitted on the control pairs that are not outliers.
    report : ResidualReport
        Per-pair residuals (control, check, outlier), summaries, condition numbers.
    precision : TransformPrecision
        Parameter and point covariances of the transform.
    height_order_loo_m : dict of int to float
        With ``select_height_order``: each anomaly order tried and its leave-one-out
        vertical RMSE, metres (empty otherwise).
    """

    transform: Transform
    report: ResidualReport
    precision: TransformPrecision
    height_order_loo_m: dict[int, float] = field(default_factory=dict)


@dataclass(frozen=True)
class TransformPrecision:
    """Propagates the fit's parameter uncertainty to any point.

    The parameter covariance is ``σ² (JᵀJ)⁻¹`` per block of parameters (plane, height,
    or the seven of a Helmert fit), with σ the a-posteriori standard deviation of unit
    weight of that block unless another is given. Point covariances follow by the
    Jacobian of the forward transform with respect to the parameters (central
    differences), so they hold for every model alike.

    Attributes
    ----------
    build : callable
        Parameter vector → Transform.
    q : ndarray, shape (p,)
        Fitted parameter vector (internal, well-scaled units).
    unit_cov : ndarray, shape (p, p)
        ``(JᵀJ)⁻¹`` per block, zero between blocks.
    blocks : ndarray of str, shape (p,)
        ``planar``, ``vertical`` or ``3d``: which σ scales each parameter.
    sigma0_m : tuple of float
        A-posteriori (planar component, vertical) σ of unit weight, metres.
    """

    build: Callable[[FloatArray], Transform]
    q: FloatArray
    unit_cov: FloatArray
    blocks: NDArray[np.str_]
    sigma0_m: tuple[float, float]

    def parameter_cov(self, sigma_m: tuple[float, float] | None = None) -> FloatArray:
        """Covariance of the internal parameters, with σ = (planar, vertical) metres."""
        sp, sz = sigma_m if sigma_m is not None else self.sigma0_m
        s3 = math.sqrt((2 * sp**2 + sz**2) / 3)
        scale = np.array([{"planar": sp, "vertical": sz, "3d": s3}[b] for b in self.blocks.tolist()])
        return self.unit_cov * np.outer(scale, scale)

    def point_cov(
        self,
        lat_deg: FloatArray,
        lon_deg: FloatArray,
        h_ellps_m: FloatArray,
        sigma_m: tuple[float, float] | None = None,
    ) -> FloatArray:
        """Covariance of the transformed local X, Y, Z at points, shape (n, 3, 3), m²."""
        cov = self.parameter_cov(sigma_m)
        step = 1e-4
        cols = []
        for i in range(len(self.q)):
            dq = np.zeros_like(self.q)
            dq[i] = step
            hi = self.build(self.q + dq).forward(lat_deg, lon_deg, h_ellps_m)
            lo = self.build(self.q - dq).forward(lat_deg, lon_deg, h_ellps_m)
            cols.append((hi - lo) / (2 * step))
        jac = np.stack(cols, axis=2)  # (n, 3, p)
        return np.asarray(np.einsum("nip,pq,njq->nij", jac, cov, jac), dtype=np.float64)

    def point_std(
        self,
        lat_deg: FloatArray,
        lon_deg: FloatArray,
        h_ellps_m: FloatArray,
        sigma_m: tuple[float, float] | None = None,
    ) -> FloatArray:
        """Standard deviations of the transformed X, Y, Z at points, shape (n, 3), metres."""
        c = self.point_cov(lat_deg, lon_deg, h_ellps_m, sigma_m)
        return np.sqrt(np.diagonal(c, axis1=1, axis2=2))


@dataclass(frozen=True)
class _Fitted:
    transform: Transform
    condition: dict[str, float]
    n_params: int
    precision: TransformPrecision
    redundancy: FloatArray  # (n, 3) redundancy numbers of each pair's X, Y, Z residual


# ============================================================================ counting
def _n_plane(params: TransformParams) -> int:
    return 4 if params.equal_scales else 5


def minimum_pairs(params: TransformParams) -> int:
    """Fewest control pairs that determine the model's parameters."""
    if params.model == "helmert7":
        return 3  # 3 pairs give 9 equations for 7 parameters
    k = anomaly_terms(params.effective_height_order)
    return max(math.ceil(_n_plane(params) / 2), k)


GCP_ONLY_MAX_HEIGHT_ORDER = 1
"""Highest altitude-anomaly order of the GCP-only baseline (see :func:`gcp_only_params`)."""


def gcp_only_params(params: TransformParams) -> TransformParams:
    """The settings of the GCP-only baseline fit (the paper's comparison) from the UAV fit's.

    Crest GCPs lie in a narrow band along the crest at nearly one height: the quadratic
    terms of an anomaly surface have too little spread across the crest to rest on, so the
    baseline fits at most a tilted plane (order :data:`GCP_ONLY_MAX_HEIGHT_ORDER`); every
    other setting is the UAV fit's.

    >>> from damwatch.params import TransformParams
    >>> gcp_only_params(TransformParams(height_order=2)).height_order
    1
    >>> gcp_only_params(TransformParams(height_order=0)).height_order
    0
    """
    order = min(params.height_order, GCP_ONLY_MAX_HEIGHT_ORDER)
    return params.model_copy(update={"height_order": order})


def _describe(params: TransformParams) -> str:
    if params.model == "helmert7":
        return "helmert7 has 7 parameters"
    k = anomaly_terms(params.effective_height_order)
    n = _n_plane(params)
    order = f" with height order {params.effective_height_order}" if params.model == "four_param" else ""
    return f"{params.model}{order} has {n + k} parameters ({n} plane, {k} height)"


# ============================================================================ geometry checks
def _spread(xy: FloatArray) -> tuple[float, float]:
    """Standard deviations along the major and minor axes of 2-D points, metres."""
    s = principal_spread(xy)
    return float(s[0]), float(s[1]) if len(s) > 1 else 0.0


def _check_geometry(pairs: ControlPairs, params: TransformParams) -> None:
    need = minimum_pairs(params)
    n = len(pairs)
    if n < need:
        raise DegenerateGeometryError(f"{_describe(params)} and needs at least {need} control pairs; got {n}")
    major, minor = _spread(pairs.local_m[:, :2])
    collinear = minor <= COLLINEAR_RATIO * major or minor < 1e-3
    if collinear and (params.model == "helmert7" or not params.equal_scales):
        what = (
            "a 3-D similarity cannot fix the rotation about that line"
            if params.model == "helmert7"
            else "separate x/y scales cannot be determined (use equal_scales, or add points off the line)"
        )
        raise DegenerateGeometryError(
            f"the {n} control points are collinear (spread {2 * major:.3f} m × {2 * minor:.3f} m "
            f"in X, Y): {what}"
        )
    if params.model != "helmert7":
        order = params.effective_height_order
        supported = _supported_order(pairs.local_m[:, :2], params.max_condition, order)
        if supported < order:
            raise DegenerateGeometryError(
                f"height order {order} needs control points spread in both X and Y, but they "
                f"span {2 * major:.3f} m × {2 * minor:.3f} m; these points support height order "
                f"{supported} at most: use height order {supported}"
            )


def _normalised(xy: FloatArray, origin: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    d = xy - origin
    scale = float(np.sqrt((d**2).sum(axis=1).mean())) or 1.0
    return d[:, 0] / scale, d[:, 1] / scale, scale


def _supported_order(xy: FloatArray, max_condition: float, up_to: int) -> int:
    u, v, _ = _normalised(xy, xy.mean(axis=0))
    for order in range(up_to, -1, -1):
        d = anomaly_design(u, v, order)
        if len(d) >= d.shape[1] and np.linalg.cond(d) <= max_condition:
            return order
    return 0


# ============================================================================ model fitters
def _lsq(
    fun: Callable[[FloatArray], FloatArray], x0: FloatArray, loss: str, f_scale: float
) -> tuple[FloatArray, FloatArray]:
    sol = least_squares(fun, x0, loss=loss, f_scale=f_scale, method="trf", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return np.asarray(sol.x, dtype=np.float64), np.asarray(sol.jac, dtype=np.float64)


def _unit_cov(jac: FloatArray) -> FloatArray:
    jtj = jac.T @ jac
    return np.asarray(np.linalg.pinv(jtj), dtype=np.float64)


def _fit_plane_anomaly(
    pairs: ControlPairs, projection: Projection, params: TransformParams, loss: str
) -> _Fitted:
    e, n = projection.forward(pairs.lat_deg, pairs.lon_deg)
    src = np.column_stack([e, n])
    dst = pairs.local_m[:, :2]
    c_src, c_dst = src.mean(axis=0), dst.mean(axis=0)
    s0, d0 = src - c_src, dst - c_dst
    mirror = fit_similarity(s0, d0, allow_reflection=True).reflected
    if mirror:
        s0 = s0 * np.array([1.0, -1.0])
    start = fit_similarity(s0, d0)
    r0, scale0 = start.rotation, start.scale
    theta0 = math.atan2(r0[1, 0], r0[0, 0])
    radius = float(np.sqrt((s0**2).sum(axis=1).mean())) or 1.0
    n_plane = _n_plane(params)
    order = params.effective_height_order
    k = anomaly_terms(order)
    origin = dst.mean(axis=0)
    u, v, scale = _normalised(dst, origin)
    powers = np.array([0, 1, 1, 2, 2, 2][:k])

    # Plane parameters in metres at the spread radius, so the problem is well scaled:
    # p = (θ·r, mx·r, my·r, tx, ty), or (θ·r, m·r, tx, ty) with equal scales; then the
    # anomaly coefficients b on coordinates normalised by ``scale``.
    def plane(p: FloatArray) -> tuple[float, float, float, FloatArray]:
        theta = p[0] / radius
        if params.equal_scales:
            return theta, p[1] / radius, p[1] / radius, p[2:4]
        return theta, p[1] / radius, p[2] / radius, p[3:5]

    def resid(p: FloatArray) -> FloatArray:
        theta, mx, my, t = plane(p)
        c, s = math.cos(theta), math.sin(theta)
        x = (1 + mx) * (c * s0[:, 0] - s * s0[:, 1]) + t[0]
        y = (1 + my) * (s * s0[:, 0] + c * s0[:, 1]) + t[1]
        return np.concatenate([x - d0[:, 0], y - d0[:, 1]])

    def build(q: FloatArray) -> Transform:
        theta, mx, my, t = plane(q[:n_plane])
        # X = A (src - c_src) + c_dst + t  =  A src + (c_dst + t - A c_src)
        shift = c_dst + t - plane_matrix(theta, mx, my, mirror) @ c_src
        coeffs = tuple(float(c) for c in q[n_plane:] / scale**powers)
        return PlaneAnomalyTransform(
            projection,
            theta,
            mx,
            my,
            float(shift[0]),
            float(shift[1]),
            mirror,
            AnomalySurface(coeffs, (float(origin[0]), float(origin[1]))),
            model="fixed_anomaly" if params.model == "fixed_anomaly" else "four_param",
        )

    m0 = (scale0 - 1.0) * radius
    p0 = np.array(
        [theta0 * radius, m0, 0.0, 0.0] if params.equal_scales else [theta0 * radius, m0, m0, 0.0, 0.0]
    )
    p, jac = _lsq(resid, p0, loss, params.f_scale_m)

    zeta = pairs.local_m[:, 2] - pairs.h_ellps_m
    design = anomaly_design(u, v, order)
    b = np.asarray(np.linalg.lstsq(design, zeta, rcond=None)[0], dtype=np.float64)
    if loss != "linear":
        b, _ = _lsq(lambda x: design @ x - zeta, b, loss, params.f_scale_m)
    q = np.concatenate([p, b])
    cov = np.zeros((n_plane + k, n_plane + k))
    cov[:n_plane, :n_plane] = _unit_cov(jac)
    cov[n_plane:, n_plane:] = _unit_cov(design)
    blocks = np.array(["planar"] * n_plane + ["vertical"] * k)
    # plane residuals are stacked (all X, then all Y); the height fit is a design of its own
    redundancy = np.column_stack([redundancy_numbers(jac).reshape(2, -1).T, redundancy_numbers(design)])
    return _Fitted(
        build(q),
        {"plane": float(np.linalg.cond(jac)), "height": float(np.linalg.cond(design))},
        n_plane + k,
        TransformPrecision(build, q, cov, blocks, (math.nan, math.nan)),
        redundancy,
    )


def _fit_helmert7(pairs: ControlPairs, projection: Projection, params: TransformParams, loss: str) -> _Fitted:
    if params.helmert_frame == "ecef":
        src = projection.to_ecef(pairs.lat_deg, pairs.lon_deg, pairs.h_ellps_m)
    else:
        e, n = projection.forward(pairs.lat_deg, pairs.lon_deg)
        src = np.column_stack([e, n, pairs.h_ellps_m])
    dst = pairs.local_m
    c_src, c_dst = src.mean(axis=0), dst.mean(axis=0)
    s0, d0 = src - c_src, dst - c_dst
    start = fit_similarity(s0, d0)
    r0, scale0 = start.rotation, start.scale
    radius = float(np.sqrt((s0**2).sum(axis=1).mean())) or 1.0
    q0 = s0 @ r0.T  # rotate once; refine a small rotation on top

    # q = (ω·r, ds·r, t): a small rotation vector and the scale in metres at the spread radius.
    def unpack(q: FloatArray) -> tuple[FloatArray, float, FloatArray]:
        return Rotation.from_rotvec(q[:3] / radius).as_matrix(), (1 + q[3] / radius) * scale0 - 1, q[4:7]

    def resid(q: FloatArray) -> FloatArray:
        r, ds, t = unpack(q)
        return np.asarray((((1 + ds) * q0 @ r.T + t) - d0).ravel(), dtype=np.float64)

    def build(q: FloatArray) -> Transform:
        r, ds, t = unpack(q)
        rot = r @ r0
        translation = c_dst + t - (1 + ds) * rot @ c_src
        return Helmert7Transform(projection, params.helmert_frame, float(ds), rot, translation)

    q, jac = _lsq(resid, np.zeros(7), loss, params.f_scale_m)
    return _Fitted(
        build(q),
        {"helmert": float(np.linalg.cond(jac))},
        7,
        TransformPrecision(build, q, _unit_cov(jac), np.array(["3d"] * 7), (math.nan, math.nan)),
        redundancy_numbers(jac).reshape(-1, 3),  # residuals stacked point by point
    )


_FITTERS: dict[str, Callable[[ControlPairs, Projection, TransformParams, str], _Fitted]] = {
    "four_param": _fit_plane_anomaly,
    "fixed_anomaly": _fit_plane_anomaly,
    "helmert7": _fit_helmert7,
}


# ============================================================================ outliers
def _robust_scales(res: FloatArray, min_sigma_m: float) -> tuple[float, float]:
    return robust_sigma(res[:, :2], min_sigma_m), robust_sigma(res[:, 2], min_sigma_m)


def _deleted_residual(
    pairs: ControlPairs,
    fit_idx: NDArray[np.intp],
    j: int,
    projection: Projection,
    params: TransformParams,
    fitter: Callable[[ControlPairs, Projection, TransformParams, str], _Fitted],
) -> tuple[FloatArray, float] | None:
    """Residual of pair ``j`` predicted by a fit of the pairs ``fit_idx``, and its test statistic.

    The statistic is the larger of the planar and vertical studentised deleted
    residuals, each divided by its limit (:func:`damwatch.adjustment.snooping_limit`),
    so that > 1 rejects the pair. The residual's variance is the noise (σ0 of the fit
    without the pair) plus the fit's own uncertainty at the pair. With σ0 estimated the
    limits are those of Student's t (vertical) and of 2·F(2, f) (planar), f the
    redundancy of σ0's component; where σ0 is below ``min_sigma_m`` the floor is taken
    as the known σ (normal and χ²₂ limits). ``None`` when the other pairs cannot
    determine the model.
    """
    sub = pairs.subset(fit_idx)
    if len(sub) < minimum_pairs(params):
        return None
    try:
        _check_geometry(sub, params)
    except DegenerateGeometryError:
        return None
    fitted = fitter(sub, projection, params, "linear")
    one = pairs.subset(np.array([j]))
    e = fitted.transform.forward(one.lat_deg, one.lon_deg, one.h_ellps_m)[0] - one.local_m[0]
    res = fitted.transform.forward(sub.lat_deg, sub.lon_deg, sub.h_ellps_m) - sub.local_m
    (s0p, dof_p), (s0z, dof_z) = sigma0_planar_vertical(res, fitted.redundancy)
    if not s0p > params.min_sigma_m:  # the floor (also for NaN): a known σ
        s0p, dof_p = params.min_sigma_m, math.inf
    if not s0z > params.min_sigma_m:
        s0z, dof_z = params.min_sigma_m, math.inf
    cov = fitted.precision.point_cov(one.lat_deg, one.lon_deg, one.h_ellps_m, sigma_m=(s0p, s0z))[0]
    t_planar = mahalanobis(e[:2], cov[:2, :2] + np.eye(2) * s0p**2)
    t_vertical = abs(float(e[2])) / math.sqrt(float(cov[2, 2]) + s0z**2)
    k = params.outlier_k
    return e, max(t_planar / snooping_limit(k, 2, dof_p), t_vertical / snooping_limit(k, 1, dof_z))


def _find_outliers(
    control: ControlPairs,
    projection: Projection,
    params: TransformParams,
    fitter: Callable[[ControlPairs, Projection, TransformParams, str], _Fitted],
    max_candidates: int = 5,
) -> tuple[BoolArray, float, float]:
    """Data snooping: reject, one at a time, the worst pair that fails the deleted-residual test.

    A robust fit (``params.loss``) ranks the pairs; the few worst are tested with
    studentised deleted residuals (see :func:`_deleted_residual`); the one with the
    largest statistic above 1 is removed and the search repeats
    (:func:`damwatch.adjustment.snoop`). Returns the outlier mask and the robust
    planar/vertical scales of the first pass.
    """
    robust = fitter(control, projection, params, params.loss)
    res = robust.transform.forward(control.lat_deg, control.lon_deg, control.h_ellps_m) - control.local_m
    sp, sz = _robust_scales(res, params.min_sigma_m)
    score = np.maximum(
        np.hypot(res[:, 0], res[:, 1]) / sp / snooping_limit(params.outlier_k, 2),
        np.abs(res[:, 2]) / sz / params.outlier_k,
    )

    def statistic(fit_idx: NDArray[np.intp], j: int) -> float | None:
        tested = _deleted_residual(control, fit_idx, j, projection, params, fitter)
        return None if tested is None else tested[1]

    keep = snoop(
        len(control),
        statistic,
        min_kept=minimum_pairs(params),
        rank=np.argsort(-score).tolist(),
        max_candidates=max_candidates,
    )
    return ~keep, sp, sz


# ============================================================================ the fit
def select_height_order(
    pairs: ControlPairs, up_to: int, max_condition: float
) -> tuple[int, dict[int, float]]:
    """The anomaly order the pairs support best, by leave-one-out vertical error.

    The height part of the plane-anomaly model, ``Z − h = ζ(X, Y)``, is linear in the
    anomaly's coefficients, so each pair's deleted residual is exact in closed form,
    ``e_i / (1 − H_ii)`` (H the hat matrix; :func:`damwatch.adjustment.deleted_residuals`),
    with the pairs' local X, Y as the design.

    Parameters
    ----------
    pairs
        The control pairs (outliers already removed).
    up_to
        Highest order to consider (0, 1 or 2); orders the spread cannot carry are skipped.
    max_condition
        As in :class:`TransformParams`.

    Returns
    -------
    order, scores
        The lowest order whose leave-one-out RMSE is within 2 % of the smallest, and the
        RMSE of each order tried, metres.
    """
    xy = pairs.local_m[:, :2]
    dz = pairs.local_m[:, 2] - pairs.h_ellps_m
    u, v, _ = _normalised(xy, xy.mean(axis=0))
    scores: dict[int, float] = {}
    for order in range(_supported_order(xy, max_condition, up_to) + 1):
        design = anomaly_design(u, v, order)
        if len(design) <= design.shape[1]:
            break
        deleted = deleted_residuals(design, dz)
        scores[order] = float(np.sqrt((deleted**2).mean()))
    if not scores:
        return 0, scores
    best = min(scores.values())
    return min(o for o, s in scores.items() if s <= 1.02 * best), scores


def fit_transform(
    pairs: ControlPairs, projection: Projection, params: TransformParams, *, source: str = "pairs"
) -> FitResult:
    """Fit a transformation and score every pair.

    Parameters
    ----------
    pairs
        Control and check pairs.
    projection
        The dam's Gauss–Krüger (or other projected) plane.
    params
        The ``transform:`` section: model, height order, robust loss, outlier test.
    source
        Name of the pairs' origin (a file), for messages.

    Returns
    -------
    FitResult

    Raises
    ------
    DegenerateGeometryError
        Too few control pairs, duplicate points, collinear points, or a horizontal
        spread that cannot carry the requested anomaly order.
    ProjectionError
        The CRS's zone is far from the data, or latitude and longitude are swapped.
    """
    projection.check_covers(pairs.lat_deg, pairs.lon_deg, source=source)
    pairs.check_duplicates()
    fitter = _FITTERS[params.model]
    control_idx = np.flatnonzero(pairs.is_control)
    control = pairs.subset(control_idx)
    _check_geometry(control, params)

    is_out, sigma_p, sigma_z = _find_outliers(control, projection, params, fitter)
    inlier_idx = control_idx[~is_out]
    inliers = pairs.subset(inlier_idx)
    order_scores: dict[int, float] = {}
    if params.select_height_order and params.model == "four_param":
        order, order_scores = select_height_order(inliers, params.height_order, params.max_condition)
        params = params.model_copy(update={"height_order": order})
    _check_geometry(inliers, params)
    final = fitter(inliers, projection, params, "linear")
    t = final.transform

    residuals = t.forward(pairs.lat_deg, pairs.lon_deg, pairs.h_ellps_m) - pairs.local_m
    outlier = np.zeros(len(pairs), dtype=bool)
    outlier[control_idx[is_out]] = True

    loo = np.full((len(pairs), 3), np.nan)
    if params.leave_one_out:
        every = np.arange(len(inliers))
        for j, i in enumerate(inlier_idx):
            deleted = _deleted_residual(inliers, np.delete(every, j), j, projection, params, fitter)
            if deleted is not None:
                loo[i] = deleted[0]

    (s0p, _), (s0z, _) = sigma0_planar_vertical(residuals[inlier_idx], final.redundancy)
    sigma0_m = (s0p, s0z)
    report = build_report(
        pairs,
        residuals,
        outlier=outlier,
        loo_residuals=loo,
        condition=final.condition,
        n_params=final.n_params,
        sigma0_m=sigma0_m,
        robust_sigma_m=(sigma_p, sigma_z),
    )
    return FitResult(t, report, replace(final.precision, sigma0_m=sigma0_m), order_scores)
