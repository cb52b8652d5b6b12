"""The least-squares adjustment pieces that the transform fit and the SfM registration share.

One place for: the closed-form similarity (Procrustes), redundancy numbers and the
a-posteriori standard deviation of unit weight σ₀ per group of observations, the
critical values of outlier tests on deleted residuals, the data-snooping loop that
rejects (and re-admits) one observation at a time, and the closed-form leave-one-out
residuals of a linear model. :mod:`damwatch.transform.fit` and
:mod:`damwatch.sfm.register` build their models, covariances and test statistics from
these; neither keeps its own copy.

Conventions: residuals are *computed minus observed*; a point's residual is a vector of
``d`` components (X, Y, Z in metres, or any other frame the caller fits in); a test
statistic is normalised by its critical value, so that a value above 1 rejects.

References
----------
W. Baarda, *A testing procedure for use in geodetic networks*, Netherlands Geodetic
Commission, Publications on Geodesy 2(5), 1968 (data snooping: one observation at a
time, σ known). A. J. Pope, *The statistics of residuals and the detection of
outliers*, NOAA Technical Report NOS 65 NGS 1, 1976 (the τ test: σ estimated from the
same adjustment). W. Förstner, "Ein Verfahren zur Schätzung von Varianz- und
Kovarianzkomponenten", Allgemeine Vermessungs-Nachrichten 86, 1979 (redundancy numbers,
σ₀ per group of observations). S. Umeyama, "Least-squares estimation of transformation
parameters between two point patterns", IEEE TPAMI 13(4), 1991; B. K. P. Horn,
"Closed-form solution of absolute orientation using unit quaternions", JOSA A 4(4), 1987
(the similarity). D. A. Belsley, E. Kuh, R. E. Welsch, *Regression Diagnostics*, Wiley,
1980, §2.1 (deleted, externally studentised residuals and the hat matrix).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2, norm
from scipy.stats import f as f_dist

from damwatch.errors import DegenerateGeometryError
from damwatch.robust import MAD_TO_SIGMA

__all__ = [
    "SimilarityFit",
    "deleted_residuals",
    "fit_similarity",
    "k_sigma_alpha",
    "leverages",
    "mahalanobis",
    "principal_spread",
    "redundancy_numbers",
    "robust_sigma",
    "scale_given_rotation",
    "sigma0",
    "sigma0_planar_vertical",
    "snoop",
    "snooping_limit",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

_NO_REDUNDANCY = 1e-9  # a redundancy below this (a sum of numbers in [0, 1]) is none


# ============================================================================ similarity
@dataclass(frozen=True)
class SimilarityFit:
    """``dst ≈ scale · rotation · src + translation`` from :func:`fit_similarity`.

    Attributes
    ----------
    rotation : ndarray, shape (d, d)
        Orthogonal; a proper rotation unless ``reflected``.
    scale : float
        Dimensionless (1 for a fit without scale).
    translation : ndarray, shape (d,)
        In the units and frame of ``dst``.
    reflected : bool
        Whether ``rotation`` has determinant −1 (only where reflections are allowed).
    """

    rotation: FloatArray
    scale: float
    translation: FloatArray
    reflected: bool

    def apply(self, points: FloatArray) -> FloatArray:
        """Map points of shape (n, d) from the source frame to the destination frame."""
        return np.asarray(
            self.scale * np.asarray(points) @ self.rotation.T + self.translation, dtype=np.float64
        )


def principal_spread(points: FloatArray) -> FloatArray:
    """RMS spread of points along their principal axes, largest first.

    Parameters
    ----------
    points : ndarray, shape (n, d)

    Returns
    -------
    ndarray, shape (min(n, d),)
        Singular values of the centred points divided by √n, in the points' units.
    """
    p = np.asarray(points, dtype=np.float64)
    c = p - p.mean(axis=0)
    return np.asarray(np.linalg.svd(c / math.sqrt(max(len(p), 1)), compute_uv=False), dtype=np.float64)


def fit_similarity(
    src: FloatArray,
    dst: FloatArray,
    *,
    allow_reflection: bool = False,
    with_scale: bool = True,
    rank_tol: float = 1e-9,
) -> SimilarityFit:
    """Least-squares similarity between two point sets in closed form (Umeyama 1991).

    Minimises ``Σ |dst_i − (s R src_i + t)|²`` over the rotation R (proper unless
    ``allow_reflection``), the scale s (1 unless ``with_scale``) and the translation t:
    with ``a``, ``b`` the centred point sets and ``bᵀa = U S Vᵀ``, ``R = U D Vᵀ`` with
    ``D = diag(1, …, 1, ±1)`` making ``det R = +1``, ``s = tr(S D) / Σ|a_i|²`` and
    ``t = b̄ − s R ā`` — the SVD form of Horn's (1987) absolute orientation, for any
    dimension d ≥ 2.

    Parameters
    ----------
    src, dst : ndarray, shape (n, d)
        Corresponding points, each in its own frame (any units; the scale converts).
    allow_reflection
        Let R be an improper orthogonal matrix where that fits better (not where the
        points span only d − 1 dimensions, which fit either way: R stays proper).
    with_scale
        Estimate s; otherwise s = 1 (a rigid motion).
    rank_tol
        Relative size, against the largest, of the (d−1)-th principal spread of either
        point set below which the rotation is not determined.

    Returns
    -------
    SimilarityFit

    Raises
    ------
    DegenerateGeometryError
        Fewer than d points, or points of either set that span fewer than d − 1
        dimensions (3-D: all on a line; 2-D: all at one place), so that the rotation is
        not unique.
    """
    a0 = np.asarray(src, dtype=np.float64)
    b0 = np.asarray(dst, dtype=np.float64)
    if a0.ndim != 2 or a0.shape != b0.shape or a0.shape[1] < 2:
        raise DegenerateGeometryError(
            "a similarity needs two point sets of the same shape (n, d), d >= 2; "
            f"got {a0.shape} and {b0.shape}"
        )
    n, d = a0.shape
    if n < d:
        raise DegenerateGeometryError(f"a {d}-D similarity needs at least {d} points; got {n}")
    for which, p in (("source", a0), ("destination", b0)):
        s = principal_spread(p)
        if s[0] <= 0 or s[d - 2] <= rank_tol * s[0]:
            shape = {3: "on a line", 2: "at one place"}.get(d, f"in fewer than {d - 1} dimensions")
            raise DegenerateGeometryError(
                f"the {n} {which} points lie {shape} (principal spreads {', '.join(f'{v:.3g}' for v in s)}): "
                f"a {d}-D similarity cannot fix the rotation; add points off it"
            )
    ma, mb = a0.mean(axis=0), b0.mean(axis=0)
    a, b = a0 - ma, b0 - mb
    u, sv, vt = np.linalg.svd(b.T @ a)
    signs = np.ones(d)
    improper = bool(np.linalg.det(u) * np.linalg.det(vt) < 0)
    # points in d − 1 dimensions (3 in 3-D, a line in 2-D) fit their mirror image as well:
    # there the reflection is not determined, and the proper rotation is kept
    reflect = allow_reflection and improper and bool(sv[-1] > rank_tol * sv[0])
    if improper and not reflect:
        signs[-1] = -1.0
    r = np.asarray(u @ np.diag(signs) @ vt, dtype=np.float64)
    scale = float((sv * signs).sum() / (a**2).sum()) if with_scale else 1.0
    return SimilarityFit(r, scale, mb - scale * r @ ma, reflect)


def scale_given_rotation(src_centred: FloatArray, dst_centred: FloatArray, rotation: FloatArray) -> float:
    """Least-squares scale of ``dst ≈ s R src`` for a fixed R: ``Σ b_i·(R a_i) / Σ|a_i|²``.

    Parameters
    ----------
    src_centred, dst_centred : ndarray, shape (n, d)
        Centred corresponding points.
    rotation : ndarray, shape (d, d)
    """
    a, b = np.asarray(src_centred), np.asarray(dst_centred)
    return float((b * (a @ rotation.T)).sum() / (a**2).sum())


# ============================================================================ redundancy and σ₀
def leverages(jac: FloatArray, prior: FloatArray | None = None) -> FloatArray:
    """Diagonal of the hat matrix ``H = J (JᵀJ + P)⁺ Jᵀ`` of a linear(ised) least-squares fit.

    Parameters
    ----------
    jac : ndarray, shape (m, p)
        Design (Jacobian) of the m observations of equal weight, any parameter scaling.
    prior : ndarray, shape (p, p), optional
        Information a prior (pseudo-observations of the parameters) adds to the normal
        matrix, in the units of ``jac``.

    Returns
    -------
    ndarray, shape (m,)
        ``h_ii`` in [0, 1]; they sum to the number of parameters the observations
        determine (p for a full-rank fit without prior, less with one).
    """
    j = np.asarray(jac, dtype=np.float64)
    normal = j.T @ j if prior is None else j.T @ j + prior
    h = np.einsum("ia,ab,ib->i", j, np.linalg.pinv(normal), j)
    return np.asarray(np.clip(h, 0.0, 1.0), dtype=np.float64)


def redundancy_numbers(jac: FloatArray, prior: FloatArray | None = None) -> FloatArray:
    """Redundancy numbers ``r_i = 1 − h_ii`` of the observations (Förstner 1979).

    ``E[v_i²] = r_i σ²`` for observations of equal variance σ², so ``Σ_{i∈g} v_i² /
    Σ_{i∈g} r_i`` estimates σ² without bias from any group g of them (:func:`sigma0`);
    their sum over all observations is the redundancy ``m − p`` of a full-rank fit.

    Parameters
    ----------
    jac, prior
        As in :func:`leverages`.

    Returns
    -------
    ndarray, shape (m,)
    """
    return 1.0 - leverages(jac, prior)


def sigma0(residuals: FloatArray, redundancy: FloatArray) -> tuple[float, float]:
    """A-posteriori standard deviation of unit weight of a group of observations.

    ``σ̂₀ = √(Σ v_i² / Σ r_i)`` over the group: for all the observations of a fit that is
    ``√(vᵀv / (m − p))``; for one group of them (the planar or the vertical components)
    the simplified variance-component estimate of Förstner (1979), unbiased where all
    observations share one σ (and the first step of the iterated estimate otherwise).

    Parameters
    ----------
    residuals : ndarray, any shape
        Residuals of the group's observations (computed minus observed), in their units.
    redundancy : ndarray, the shape of ``residuals``
        Their redundancy numbers (:func:`redundancy_numbers`).

    Returns
    -------
    sigma0, dof
        σ̂₀ in the residuals' units (NaN without redundancy) and the group's redundancy
        ``Σ r_i`` (its degrees of freedom, not necessarily whole).
    """
    dof = float(np.sum(redundancy))
    if dof <= _NO_REDUNDANCY:
        return math.nan, 0.0
    return math.sqrt(float(np.sum(np.square(residuals))) / dof), dof


def sigma0_planar_vertical(
    residuals: FloatArray, redundancy: FloatArray
) -> tuple[tuple[float, float], tuple[float, float]]:
    """:func:`sigma0` of the planar (X, Y) and the vertical (Z) components of point residuals.

    Parameters
    ----------
    residuals : ndarray, shape (n, 3)
        Residuals of n points in a local frame with Z up, metres.
    redundancy : ndarray, shape (n, 3)
        Their redundancy numbers.

    Returns
    -------
    (sigma0, dof) planar, (sigma0, dof) vertical
        σ̂₀ per planar component and vertical, metres (NaN without redundancy), and each
        group's redundancy. For separate plane and height fits the redundancies are
        ``2n − p_plane`` and ``n − p_height``; for a 3-D similarity they share ``3n − 7``
        as its geometry dictates (a flat layout puts about 4 of the 7 parameters in the
        plane, 3 in Z), not in a fixed 2 : 1.
    """
    res, red = np.asarray(residuals), np.asarray(redundancy)
    return sigma0(res[:, :2], red[:, :2]), sigma0(res[:, 2], red[:, 2])


def robust_sigma(values: FloatArray, floor: float) -> float:
    """σ from the median absolute value (of zero-centred residuals), at least ``floor``."""
    v = np.asarray(values, dtype=np.float64)
    return max(MAD_TO_SIGMA * float(np.median(np.abs(v))), floor) if v.size else floor


# ============================================================================ outlier tests
def k_sigma_alpha(k: float) -> float:
    """False-alarm rate of a two-sided 1-D k-sigma test, ``2 Φ(−k)`` (k = 3.5: 4.65e-4)."""
    return 2.0 * float(norm.sf(k))


def snooping_limit(k: float, dim: int, sigma_dof: float = math.inf) -> float:
    """Critical value of ``√(eᵀ C⁻¹ e)`` for a d-component residual at the rate of a k-sigma test.

    The false-alarm rate is ``α = 2 Φ(−k)`` per test (:func:`k_sigma_alpha`).

    - σ known (``sigma_dof`` infinite): ``eᵀ C⁻¹ e ~ χ²_d``, the limit is the
      ``√χ²_d(1 − α)`` quantile — Baarda's data snooping (``k`` itself for d = 1).
    - σ estimated with f degrees of freedom independently of e (from a fit without
      the tested point, as for a deleted residual): ``eᵀ C⁻¹ e / d ~ F(d, f)``, the limit
      is ``√(d · F_{d,f}(1 − α))`` (Student's t_f for d = 1). This externally
      studentised test is Pope's (1976) τ test in another form: τ and t are monotone
      functions of each other, ``τ = t √r / √(r − 1 + t²)`` with r = f + 1.

    Parameters
    ----------
    k
        Sigma multiple of the equivalent two-sided 1-D test with known σ.
    dim
        Number of components d of the residual (1, 2 or 3).
    sigma_dof
        Degrees of freedom f of the σ that scales C (``math.inf``: a-priori σ).

    Returns
    -------
    float
        The limit, in units of the residual's standard deviation.
    """
    alpha = k_sigma_alpha(k)
    if math.isinf(sigma_dof):
        return k if dim == 1 else math.sqrt(float(chi2.isf(alpha, dim)))
    if not sigma_dof > 0:
        raise ValueError(f"snooping_limit needs sigma_dof > 0; got {sigma_dof}")
    return math.sqrt(dim * float(f_dist.isf(alpha, dim, sigma_dof)))


def mahalanobis(e: FloatArray, cov: FloatArray) -> float:
    """``√(eᵀ C⁻¹ e)`` of a residual e, shape (d,), with covariance C, shape (d, d)."""
    ev = np.atleast_1d(np.asarray(e, dtype=np.float64))
    c = np.atleast_2d(np.asarray(cov, dtype=np.float64))
    return math.sqrt(float(ev @ np.linalg.solve(c, ev)))


def snoop(
    n: int,
    statistic: Callable[[IntArray, int], float | None],
    *,
    min_kept: int,
    keep: BoolArray | None = None,
    rank: Sequence[int] | None = None,
    max_candidates: int | None = None,
    readmit: bool = False,
    max_rounds: int | None = None,
) -> BoolArray:
    """Data snooping (Baarda 1968): reject the worst failing observation, one at a time.

    Each round tests the kept observations j (or the first ``max_candidates`` of them
    in ``rank`` order) by ``statistic(others, j)`` — j's residual under a fit of the
    other kept observations, normalised so that > 1 fails — and rejects the one with the
    largest statistic above 1, while more than ``min_kept`` remain. With ``readmit``,
    once none fails, the rejected observation that passes best against the kept ones
    comes back, and the search repeats (at most ``max_rounds`` times, 4 n by default).

    Parameters
    ----------
    n
        Number of observations (points).
    statistic
        ``(fit_indices, j) -> float or None``: the normalised test statistic of
        observation j against a fit of the observations ``fit_indices`` (increasing);
        ``None`` where those cannot determine the model (never rejected, never readmitted).
    min_kept
        Rejections stop when this many observations are kept (the fewest that
        determine the model, or more).
    keep
        Observations kept at the start, shape (n,) (all by default).
    rank
        Order in which to consider candidates (largest suspicion first); index order
        by default. Ties go to the first.
    max_candidates
        Test only this many kept candidates per round (all by default).
    readmit
        Give rejected observations that pass another chance.
    max_rounds
        Bound on the rejection/readmission rounds.

    Returns
    -------
    ndarray of bool, shape (n,)
        The observations kept.
    """
    kept = np.ones(n, dtype=bool) if keep is None else np.asarray(keep, dtype=bool).copy()
    order = list(range(n)) if rank is None else [int(i) for i in rank]
    for _ in range(max_rounds if max_rounds is not None else 4 * n):
        changed = False
        while kept.sum() > min_kept:
            idx = np.flatnonzero(kept)
            candidates = [i for i in order if kept[i]][:max_candidates]
            worst, worst_stat = -1, 1.0
            for j in candidates:
                t = statistic(np.setdiff1d(idx, [j]), j)
                if t is not None and t > worst_stat:
                    worst, worst_stat = j, t
            if worst < 0:
                break
            kept[worst] = False
            changed = True
        if not readmit:
            break
        idx = np.flatnonzero(kept)
        back: list[tuple[float, int]] = []
        for out in np.flatnonzero(~kept).tolist():
            t = statistic(idx, out)
            if t is not None and t <= 1.0:
                back.append((t, out))
        if back:
            kept[min(back)[1]] = True
            changed = True
        if not changed:
            break
    return kept


# ============================================================================ leave-one-out
def deleted_residuals(design: FloatArray, y: FloatArray) -> FloatArray:
    """Leave-one-out residuals of a linear least-squares fit, in closed form.

    The residual of observation i predicted by the fit without it is
    ``v_i / (1 − h_ii)`` (v the residual of the fit with it, h the leverage), as a
    refit without each observation would give, at the cost of one fit.

    Parameters
    ----------
    design : ndarray, shape (m, p)
        Design matrix of the model ``y ≈ design @ x``.
    y : ndarray, shape (m,)
        Observations.

    Returns
    -------
    ndarray, shape (m,)
        Predicted minus observed, in the units of y.
    """
    a = np.asarray(design, dtype=np.float64)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    v = a @ coef - y
    return np.asarray(v / np.clip(1.0 - leverages(a), 1e-9, None), dtype=np.float64)
