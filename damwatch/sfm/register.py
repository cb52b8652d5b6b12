"""Registering a reconstruction to the dam's GCPs: triangulation, similarity, residuals.

Two steps, the paper's step 3:

1. :func:`triangulate_gcps` — each GCP's position in the model's frame from its image
   observations: RANSAC over pairs of views (two-view linear triangulation, scored by the
   reprojection error in every view), then a non-linear least-squares refinement of the
   reprojection error through the lens model (:func:`damwatch.camera.project`), repeated
   while the set of agreeing observations changes.
2. :func:`register` — the similarity ``local = s · R · model + t`` from the control GCPs:
   RANSAC over triplets (Umeyama's closed form, scored with a truncated quadratic cost),
   then data snooping with studentised deleted residuals (as :mod:`damwatch.transform.fit`
   does for the plane transforms): the worst control that fails the k-sigma test is left
   out, one at a time, and a left-out control that passes against the others comes back.
   The final similarity is the least-squares (Umeyama) fit to the controls kept. The
   similarity, σ₀, the test limits and the snooping loop are those of
   :mod:`damwatch.adjustment`.
   Residuals of every GCP, leave-one-out residuals of the controls and the summaries come
   in the report form of :mod:`damwatch.transform.report`.

Frames: positions from :func:`triangulate_gcps` are in the model's frame (for a
``"prior"`` model, projected GNSS coordinates minus ``SfmModel.offset_m``); the similarity
maps that frame to the dam's local (X, Y, Z), metres.

References
----------
S. Umeyama, "Least-squares estimation of transformation parameters between two point
patterns", IEEE TPAMI 13(4), 1991. R. Hartley, A. Zisserman, *Multiple View Geometry*,
2nd ed., §12.2 (linear triangulation). W. Baarda, *A testing procedure for use in geodetic
networks*, 1968 (data snooping).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from damwatch.adjustment import (
    fit_similarity,
    mahalanobis,
    principal_spread,
    redundancy_numbers,
    robust_sigma,
    scale_given_rotation,
    sigma0_planar_vertical,
    snoop,
    snooping_limit,
)
from damwatch.camera import CameraError, Intrinsics, Pose, project
from damwatch.errors import DegenerateGeometryError
from damwatch.sfm.gcps import GcpObservation, GroundControl
from damwatch.sfm.model import SfmModel, Similarity, View
from damwatch.transform.pairs import ControlPairs
from damwatch.transform.report import ResidualReport, build_report

__all__ = [
    "RegisterOptions",
    "Registration",
    "TriangulatedGcp",
    "TriangulationOptions",
    "level_tilt_rad",
    "register",
    "triangulate_gcps",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_DUPLICATE_M = 1e-3


# ============================================================================ triangulation
@dataclass(frozen=True)
class TriangulationOptions:
    """How :func:`triangulate_gcps` decides which observations agree.

    Attributes
    ----------
    inlier_px
        Largest reprojection error, pixels, of an observation that agrees with a position
        (a marker clicked 5 px off, or the wrong marker, is rejected).
    min_views
        Fewest agreeing observations, each in another image.
    min_angle_deg
        Smallest largest angle between two agreeing rays, degrees: below it the position
        along the viewing direction is not determined.
    max_pairs
        At most this many view pairs are tried (all of them if fewer; a seeded sample if more).
    pixel_sigma_px
        A-priori standard deviation of an observation, pixels, for the position covariance.
    seed
        Seed of the pair sample.
    """

    inlier_px: float = 4.0
    min_views: int = 2
    min_angle_deg: float = 2.0
    max_pairs: int = 2000
    pixel_sigma_px: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.inlier_px > 0 or self.min_views < 2 or not 0 <= self.min_angle_deg < 90:
            raise ValueError(
                "TriangulationOptions need inlier_px > 0, min_views >= 2 and 0 <= min_angle_deg < 90; "
                f"got {self}"
            )


@dataclass(frozen=True, eq=False)
class TriangulatedGcp:
    """One GCP triangulated in the model's frame.

    Attributes
    ----------
    name
        GCP name.
    position_m
        Position in the model's frame, shape (3,); NaN where ``problem`` is set.
    n_views
        Number of agreeing observations used.
    mean_error_px, max_error_px
        Mean and largest reprojection error of those, pixels.
    max_angle_deg
        Largest angle between two of their rays, degrees (the intersection's strength).
    rms_error_px
        Root mean square of those reprojection errors, pixels.
    images
        The images of the observations used.
    rejected
        ``(image, reason)`` of each observation left out (reprojection error too large, a
        pixel the lens model cannot undistort).
    ignored
        Images of observations whose image is not registered in the model (not used).
    covariance_m2
        Covariance of ``position_m``, (3, 3), model units², for observations of standard
        deviation ``pixel_sigma_px`` per image axis (poses taken as exact); NaN where not
        determined.
    pixel_sigma_px
        The σ for which ``covariance_m2`` holds, pixels.
    problem
        Why the GCP has no position, or ``None``.
    """

    name: str
    position_m: FloatArray
    n_views: int
    mean_error_px: float
    max_error_px: float
    max_angle_deg: float
    rms_error_px: float = math.nan
    images: tuple[str, ...] = ()
    rejected: tuple[tuple[str, str], ...] = ()
    ignored: tuple[str, ...] = ()
    covariance_m2: FloatArray = field(default_factory=lambda: np.full((3, 3), np.nan))
    pixel_sigma_px: float = 1.0
    problem: str | None = None

    @property
    def ok(self) -> bool:
        """Whether the GCP has a position."""
        return self.problem is None

    @property
    def std_m(self) -> FloatArray:
        """Standard deviations of the position, shape (3,), model units."""
        return np.sqrt(np.diag(self.covariance_m2))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (NaN becomes ``None``)."""
        return {
            "name": self.name,
            "position_m": _clean(self.position_m.tolist()),
            "n_views": self.n_views,
            "mean_error_px": _clean(self.mean_error_px),
            "max_error_px": _clean(self.max_error_px),
            "max_angle_deg": _clean(self.max_angle_deg),
            "rms_error_px": _clean(self.rms_error_px),
            "images": list(self.images),
            "rejected": [list(r) for r in self.rejected],
            "ignored": list(self.ignored),
            "covariance_m2": _clean(self.covariance_m2.tolist()),
            "pixel_sigma_px": self.pixel_sigma_px,
            "problem": self.problem,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TriangulatedGcp:
        """Inverse of :meth:`to_dict`."""
        return cls(
            str(d["name"]),
            _arr(d["position_m"], (3,)),
            int(d["n_views"]),
            _num(d["mean_error_px"]),
            _num(d["max_error_px"]),
            _num(d["max_angle_deg"]),
            _num(d.get("rms_error_px")),
            tuple(str(i) for i in d.get("images", ())),
            tuple((str(a), str(b)) for a, b in d.get("rejected", ())),
            tuple(str(i) for i in d.get("ignored", ())),
            _arr(d.get("covariance_m2"), (3, 3)),
            float(d.get("pixel_sigma_px", 1.0)),
            d.get("problem"),
        )


def triangulate_gcps(
    model: SfmModel,
    observations: Sequence[GcpObservation],
    *,
    options: TriangulationOptions | None = None,
) -> dict[str, TriangulatedGcp]:
    """Triangulate every observed GCP in the model's frame.

    Parameters
    ----------
    model
        The reconstruction; its views' poses and refined intrinsics are used.
    observations
        GCP observations, pixels (corner convention). An observation's image is matched
        to a view by file name, then base name, then name without extension (if that is
        unique); observations of images the model did not register are ignored and listed
        in ``TriangulatedGcp.ignored``.
    options
        Thresholds; :class:`TriangulationOptions` defaults.

    Returns
    -------
    dict of str to TriangulatedGcp
        Every GCP with an observation, by name, in name order — also those that could not
        be triangulated (``problem`` says why: too few registered views, no two views that
        agree, rays nearly parallel).
    """
    opt = options or TriangulationOptions()
    resolve = _view_resolver(model)
    by_gcp: dict[str, list[GcpObservation]] = {}
    for o in observations:
        by_gcp.setdefault(o.gcp, []).append(o)
    rng = np.random.default_rng(opt.seed)
    return {name: _triangulate_one(name, by_gcp[name], resolve, opt, rng) for name in sorted(by_gcp)}


def _view_resolver(model: SfmModel) -> dict[str, View]:
    table: dict[str, View] = {}
    stems: dict[str, list[View]] = {}
    for key, v in model.views.items():
        stems.setdefault(Path(key).stem, []).append(v)
    for stem, views in stems.items():
        if len(views) == 1:
            table.setdefault(stem, views[0])
    for key, v in model.views.items():
        table[Path(key).name] = v
    for key, v in model.views.items():
        table[key] = v
    return table


def _lookup(resolve: Mapping[str, View], image: str) -> View | None:
    for k in (image, Path(image).name, Path(image).stem):
        if k in resolve:
            return resolve[k]
    return None


@dataclass(frozen=True, eq=False)
class _Obs:
    view: View
    pose: Pose  # centre relative to the GCP's origin, for conditioning
    uv: FloatArray
    xy: FloatArray  # undistorted normalised coordinates


def _failed(
    name: str,
    problem: str,
    *,
    n: int = 0,
    rejected: Sequence[tuple[str, str]] = (),
    ignored: Sequence[str] = (),
) -> TriangulatedGcp:
    return TriangulatedGcp(
        name,
        np.full(3, np.nan),
        n,
        math.nan,
        math.nan,
        math.nan,
        math.nan,
        (),
        tuple(rejected),
        tuple(ignored),
        np.full((3, 3), np.nan),
        1.0,
        problem,
    )


def _triangulate_one(
    name: str,
    obs: list[GcpObservation],
    resolve: Mapping[str, View],
    opt: TriangulationOptions,
    rng: np.random.Generator,
) -> TriangulatedGcp:
    ignored: list[str] = []
    rejected: list[tuple[str, str]] = []
    found: list[tuple[View, FloatArray, FloatArray]] = []
    for o in obs:
        view = _lookup(resolve, o.image)
        if view is None:
            ignored.append(o.image)
            continue
        uv = np.array([o.u_px, o.v_px], dtype=np.float64)
        try:
            xy = view.camera.from_pixels(uv[None, :])[0]
        except CameraError:
            rejected.append((o.image, "the lens model cannot undistort this pixel"))
            continue
        found.append((view, uv, xy))
    n_images = len({id(v) for v, _, _ in found})
    if n_images < opt.min_views:
        where = f"; {len(ignored)} observation(s) in unregistered images" if ignored else ""
        return _failed(
            name,
            f"observed in {n_images} registered image(s), needs {opt.min_views}{where}",
            rejected=rejected,
            ignored=ignored,
        )
    origin = np.mean([v.pose.center_m for v, _, _ in found], axis=0)
    items = [_Obs(v, Pose(v.pose.R, v.pose.center_m - origin), uv, xy) for v, uv, xy in found]

    candidates = _pair_candidates(items, opt, rng)
    if len(candidates) == 0:
        return _failed(
            name,
            f"no two of its {len(items)} views see it under {opt.min_angle_deg:g}° or more apart",
            rejected=rejected,
            ignored=ignored,
        )
    errors = _errors(items, candidates)
    cost = np.minimum(errors, opt.inlier_px) ** 2
    best = candidates[int(np.argmin(cost.sum(axis=1)))]
    inl = errors[int(np.argmin(cost.sum(axis=1)))] < opt.inlier_px

    position, jac = best, np.zeros((0, 3))
    for _ in range(8):
        if _distinct_views(items, inl) < opt.min_views:
            break
        position, jac = _refine(items, inl, position)
        err = _errors(items, position[None, :])[0]
        new = err < opt.inlier_px
        if np.array_equal(new, inl):
            break
        inl = new
    err = _errors(items, position[None, :])[0]
    inl = err < opt.inlier_px
    for it, e, ok in zip(items, err, inl, strict=True):
        if not ok:
            txt = "behind the camera" if not math.isfinite(e) else f"reprojection error {e:.1f} px"
            rejected.append((it.view.name, f"{txt} > {opt.inlier_px:g} px"))
    n_agree = _distinct_views(items, inl)
    if n_agree < opt.min_views:
        finite = np.sort(err[np.isfinite(err)])
        smallest = (
            f"smallest errors {', '.join(f'{e:.1f}' for e in finite[:3])} px"
            if len(finite)
            else "the best position lies behind the cameras"
        )
        return _failed(
            name,
            f"only {n_agree} of its {len(items)} views agree within {opt.inlier_px:g} px "
            f"({smallest}): check the marked pixels",
            n=n_agree,
            rejected=rejected,
            ignored=ignored,
        )
    used = [it for it, ok in zip(items, inl, strict=True) if ok]
    angle = _max_angle_deg([it.pose.center_m for it in used], position)
    if angle < opt.min_angle_deg:
        return _failed(
            name,
            f"its {len(used)} agreeing rays meet at {angle:.2f}° at most (< {opt.min_angle_deg:g}°): "
            "the position along the viewing direction is not determined; add images from other positions",
            n=len(used),
            rejected=rejected,
            ignored=ignored,
        )
    position, jac = _refine(items, inl, position)
    err = _errors(items, position[None, :])[0]
    jtj = jac.T @ jac
    cov = (
        np.linalg.inv(jtj) * opt.pixel_sigma_px**2 if np.linalg.cond(jtj) < 1e14 else np.full((3, 3), np.nan)
    )
    return TriangulatedGcp(
        name,
        position + origin,
        len(used),
        float(err[inl].mean()),
        float(err[inl].max()),
        angle,
        float(np.sqrt((err[inl] ** 2).mean())),
        tuple(it.view.name for it in used),
        tuple(rejected),
        tuple(ignored),
        np.asarray(cov, dtype=np.float64),
        opt.pixel_sigma_px,
        None,
    )


def _distinct_views(items: Sequence[_Obs], mask: BoolArray) -> int:
    return len({id(it.view) for it, m in zip(items, mask, strict=True) if m})


def _pair_candidates(
    items: Sequence[_Obs], opt: TriangulationOptions, rng: np.random.Generator
) -> FloatArray:
    """Two-view linear (DLT) triangulations, shape (m, 3), of view pairs wide enough apart."""
    n = len(items)
    pairs = np.array(list(itertools.combinations(range(n), 2)), dtype=np.intp).reshape(-1, 2)
    if len(pairs) > opt.max_pairs:
        pairs = pairs[np.sort(rng.choice(len(pairs), opt.max_pairs, replace=False))]
    proj = np.stack([np.column_stack([it.pose.R, it.pose.translation_m]) for it in items])  # (n, 3, 4)
    xy = np.stack([it.xy for it in items])
    rays = np.stack([it.pose.R.T @ np.array([*it.xy, 1.0]) for it in items])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    i, j = pairs[:, 0], pairs[:, 1]
    cos = np.clip(np.einsum("ij,ij->i", rays[i], rays[j]), -1.0, 1.0)
    wide = np.degrees(np.arccos(cos)) >= max(opt.min_angle_deg / 4, 0.05)
    same = np.array([items[a].view is items[b].view for a, b in pairs], dtype=bool).reshape(-1)
    i, j = i[wide & ~same], j[wide & ~same]
    if len(i) == 0:
        return np.zeros((0, 3))
    a = np.stack(
        [
            xy[i, 0, None] * proj[i, 2] - proj[i, 0],
            xy[i, 1, None] * proj[i, 2] - proj[i, 1],
            xy[j, 0, None] * proj[j, 2] - proj[j, 0],
            xy[j, 1, None] * proj[j, 2] - proj[j, 1],
        ],
        axis=1,
    )  # (m, 4, 4)
    a /= np.linalg.norm(a, axis=2, keepdims=True)
    _, _, vt = np.linalg.svd(a)
    h = vt[:, -1, :]
    ok = np.abs(h[:, 3]) > 1e-12
    pts = h[ok, :3] / h[ok, 3:4]
    return np.asarray(pts, dtype=np.float64)


def _errors(items: Sequence[_Obs], points: FloatArray) -> FloatArray:
    """Reprojection errors, pixels, shape (m, n): each point in each view; inf behind a camera."""
    out = np.empty((len(points), len(items)))
    for k, it in enumerate(items):
        try:
            uv, _, front = project(it.view.camera, it.pose, points)
        except CameraError:
            out[:, k] = np.inf
            continue
        e = np.linalg.norm(uv - it.uv, axis=1)
        out[:, k] = np.where(front & np.isfinite(e), e, np.inf)
    return out


def _refine(items: Sequence[_Obs], inl: BoolArray, x0: FloatArray) -> tuple[FloatArray, FloatArray]:
    used = [it for it, ok in zip(items, inl, strict=True) if ok]
    cams: list[tuple[Intrinsics, Pose, FloatArray]] = [(it.view.camera, it.pose, it.uv) for it in used]

    def resid(x: FloatArray) -> FloatArray:
        out = np.empty(2 * len(cams))
        for k, (cam, pose, uv) in enumerate(cams):
            p, _, front = project(cam, pose, x[None, :])
            out[2 * k : 2 * k + 2] = p[0] - uv if front[0] else 1e6
        return out

    sol = least_squares(resid, x0, method="lm", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return np.asarray(sol.x, dtype=np.float64), np.asarray(sol.jac, dtype=np.float64)


def _max_angle_deg(centres: Sequence[FloatArray], point: FloatArray) -> float:
    d = np.asarray(centres) - point
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    cos = np.clip(d @ d.T, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos.min())))


# ============================================================================ registration
@dataclass(frozen=True)
class RegisterOptions:
    """How :func:`register` finds the similarity and its outliers.

    Attributes
    ----------
    ransac_threshold_m
        Residual, local metres, under which a control GCP agrees with a triplet's
        similarity (the truncation of the RANSAC cost).
    max_triplets
        At most this many triplets are tried (all if fewer; a seeded sample if more).
    outlier_k
        k of the deleted-residual test: a control is an outlier where its residual's
        Mahalanobis length exceeds the χ²₃ quantile with the false-alarm rate of a
        two-sided 1-D k-sigma test (k = 3.5: 4.7e-4, limit 4.22).
    local_sigma_m
        σ per axis of the GCP table's local coordinates, metres (total station and target
        centring); added to each GCP's triangulation covariance, and the floor that keeps
        noise-free data from making every tiny residual an outlier.
    use_triangulation_covariance
        Weigh each GCP by its triangulation covariance (scaled by the pixel σ estimated
        from all the GCPs' reprojection errors); otherwise every GCP gets ``local_sigma_m``
        alone (times the variance factor).
    collinear_ratio
        Control GCPs whose second spread (singular value) is below this fraction of the
        first lie on a line, which cannot fix the rotation about it.
    leave_one_out
        Also score every control GCP by the similarity of the others.
    seed
        Seed of the triplet sample.
    levelled
        Keep the model's level: for a model already levelled by its GNSS priors and GCPs
        that lie along a crest — a near-line cannot fix the rotation about itself, and a
        few mm of noise across 2 m of crest would tilt cameras 70 m up by decimetres. With
        ``level_sigma_rad`` 0 the model turns about the vertical only (scale, rotation
        about Z, shift: 5 parameters); see there otherwise.
    level_sigma_rad
        σ of the model's level against the dam's vertical, radians, for a ``levelled``
        registration: the deflection of the vertical between the GNSS ellipsoid's normal
        and the plumb line that levelled the local datum (10–20″ in hilly ground), and
        the GNSS block's own levelling. Above 0 the two tilts are free parameters held to
        the model's level by a zero-mean prior of this σ, weighed against the control
        GCPs' vertical noise: the tilt along a crest, which its GCPs do fix, follows the
        GCPs, the tilt across it stays with the GNSS.
    fixed_scale
        Keep the model's scale (s = 1): for a model in the metric GNSS prior frame, whose
        scale the RTK positions fix to a few ppm, where GCPs along a crest would fix it
        to ~100 ppm only.
    """

    ransac_threshold_m: float = 0.25
    max_triplets: int = 5000
    outlier_k: float = 3.5
    local_sigma_m: float = 0.005
    use_triangulation_covariance: bool = True
    collinear_ratio: float = 1e-3
    leave_one_out: bool = True
    seed: int = 0
    levelled: bool = False
    fixed_scale: bool = False
    level_sigma_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (self.ransac_threshold_m > 0 and self.outlier_k > 0 and self.local_sigma_m > 0):
            raise ValueError(f"RegisterOptions need positive thresholds; got {self}")
        if not self.level_sigma_rad >= 0:
            raise ValueError(f"RegisterOptions.level_sigma_rad must be >= 0; got {self.level_sigma_rad}")


@dataclass(frozen=True, eq=False)
class Registration:
    """The similarity model → local and how well the GCPs fit it.

    Attributes
    ----------
    similarity
        ``local = scale · R · model + t``.
    report
        Residuals (transformed minus given, local metres) of every GCP with a position:
        control (used), check, outlier (a control left out); leave-one-out residuals of the
        controls used; summaries; ``n_params`` 7; ``sigma0_m`` and ``robust_sigma_m``
        (planar component, vertical).
    used
        Control GCPs in the final fit.
    flagged
        Control GCPs left out as outliers.
    unusable
        GCPs of the table (control or check) without a position, and why.
    unknown
        Triangulated GCPs that the table does not list (not used).
    gcps
        The triangulations used, by name.
    pixel_sigma_px
        σ of an image observation, pixels, estimated from the reprojection errors of all
        the GCPs with a position (NaN without redundancy): it scales their covariances.
    """

    similarity: Similarity
    report: ResidualReport
    used: tuple[str, ...]
    flagged: tuple[str, ...]
    unusable: dict[str, str]
    unknown: tuple[str, ...]
    gcps: dict[str, TriangulatedGcp]
    pixel_sigma_px: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form for ``registration.json`` (NaN becomes ``None``)."""
        s = self.similarity
        return {
            "damwatch_registration": 1,
            "similarity": {
                "scale": float(s.scale),
                "rotation": np.asarray(s.rotation).tolist(),
                "translation_m": np.asarray(s.translation_m).tolist(),
                "direction": "model -> local",
            },
            "used": list(self.used),
            "flagged": list(self.flagged),
            "unusable": dict(self.unusable),
            "unknown": list(self.unknown),
            "pixel_sigma_px": _clean(float(self.pixel_sigma_px)),
            "report": self.report.to_dict(),
            "gcps": {k: v.to_dict() for k, v in self.gcps.items()},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Registration:
        """Inverse of :meth:`to_dict`."""
        s = d["similarity"]
        return cls(
            Similarity(float(s["scale"]), _arr(s["rotation"], (3, 3)), _arr(s["translation_m"], (3,))),
            ResidualReport.from_dict(dict(d["report"])),
            tuple(d["used"]),
            tuple(d["flagged"]),
            {str(k): str(v) for k, v in d.get("unusable", {}).items()},
            tuple(d.get("unknown", ())),
            {str(k): TriangulatedGcp.from_dict(v) for k, v in d.get("gcps", {}).items()},
            _num(d.get("pixel_sigma_px")),
        )


def register(
    triangulated: Mapping[str, TriangulatedGcp],
    control: Sequence[GroundControl],
    *,
    options: RegisterOptions | None = None,
) -> Registration:
    """Fit the similarity that puts the model into the dam's local frame.

    Parameters
    ----------
    triangulated
        GCP positions in the model's frame (:func:`triangulate_gcps`).
    control
        The GCP table: local positions and roles. ``control`` GCPs are fitted, ``check``
        GCPs only scored.
    options
        Thresholds; :class:`RegisterOptions` defaults.

    Returns
    -------
    Registration

    Raises
    ------
    DegenerateGeometryError
        Fewer than 3 control GCPs with a position (the message names each missing or
        unusable one and why), control GCPs on a line, two GCPs of the table at one
        position, or a name used twice in the table.
    """
    opt = options or RegisterOptions()
    names = [g.name for g in control]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DegenerateGeometryError(f"GCP name(s) {', '.join(dup)} appear more than once in the GCP table")
    unusable: dict[str, str] = {}
    usable: list[GroundControl] = []
    for g in control:
        t = triangulated.get(g.name)
        if t is None:
            unusable[g.name] = "not observed in any image"
        elif not t.ok:
            unusable[g.name] = t.problem or "no position"
        elif not np.isfinite(t.position_m).all():
            unusable[g.name] = "its triangulated position is not finite"
        else:
            usable.append(g)
    known = set(names)
    unknown = tuple(sorted(n for n in triangulated if n not in known))
    ctrl = [g for g in usable if g.role == "control"]
    if len(ctrl) < 3:
        missing = [
            f"{g.name} ({unusable[g.name]})" for g in control if g.role == "control" and g.name in unusable
        ]
        checks = [g.name for g in usable if g.role == "check"]
        more = f"; usable check GCPs that could serve as control: {', '.join(checks)}" if checks else ""
        raise DegenerateGeometryError(
            f"the similarity needs at least 3 control GCPs with a position, found {len(ctrl)}"
            f"{' (' + ', '.join(g.name for g in ctrl) + ')' if ctrl else ''}; unusable control GCPs: "
            f"{'; '.join(missing) or 'none (the table has too few control GCPs)'}{more}. "
            "Mark the GCPs in more images or give more GCPs the role control"
        )
    dst = np.array([g.local_m for g in ctrl])
    _check_control_geometry(ctrl, dst, opt)
    pixel_sigma = _pixel_sigma([triangulated[g.name] for g in usable])
    problem = _Problem(
        np.array([triangulated[g.name].position_m for g in ctrl]),
        dst,
        _model_covariances([triangulated[g.name] for g in ctrl], pixel_sigma, opt),
        opt,
    )
    problem = replace(problem, tilt_weight_m2=_tilt_weight(problem))
    consensus, robust = _ransac(problem)
    keep = _snoop(problem, consensus)
    final = problem.fit(np.flatnonzero(keep))

    rows = usable
    model_pts = np.array([triangulated[g.name].position_m for g in rows])
    local_pts = np.array([g.local_m for g in rows])
    residuals = final.sim.apply(model_pts) - local_pts
    flagged_names = {g.name for g, k in zip(ctrl, keep, strict=True) if not k}
    outlier = np.array([g.name in flagged_names for g in rows], dtype=bool)
    loo = np.full((len(rows), 3), np.nan)
    if opt.leave_one_out:
        kept_idx = np.flatnonzero(keep)
        row_of = {g.name: i for i, g in enumerate(rows)}
        for j in kept_idx:
            tested = _deleted(problem, np.setdiff1d(kept_idx, [j]), int(j))
            if tested is not None:
                loo[row_of[ctrl[j].name]] = tested[0]
    kept_names = {g.name for g, k in zip(ctrl, keep, strict=True) if k}
    (s0p, _), (s0z, _) = sigma0_planar_vertical(
        residuals[np.array([g.name in kept_names for g in rows], dtype=bool)],
        redundancy_numbers(final.jac, final.prior).reshape(-1, 3),  # jac rows: X, Y, Z per control
    )
    pairs = ControlPairs.from_arrays(
        [g.name for g in rows],
        [g.geodetic[0] if g.geodetic else math.nan for g in rows],
        [g.geodetic[1] if g.geodetic else math.nan for g in rows],
        [g.geodetic[2] if g.geodetic else math.nan for g in rows],
        local_pts,
        [g.role for g in rows],
    )
    report = build_report(
        pairs,
        residuals,
        outlier=outlier,
        loo_residuals=loo,
        condition={"similarity": final.condition},
        n_params=int(final.jac.shape[1]),
        sigma0_m=(s0p, s0z),
        robust_sigma_m=robust,
    )
    return Registration(
        final.sim,
        report,
        tuple(g.name for g, k in zip(ctrl, keep, strict=True) if k),
        tuple(g.name for g, k in zip(ctrl, keep, strict=True) if not k),
        unusable,
        unknown,
        {g.name: triangulated[g.name] for g in rows},
        pixel_sigma,
    )


def _check_control_geometry(ctrl: Sequence[GroundControl], dst: FloatArray, opt: RegisterOptions) -> None:
    for a, b in itertools.combinations(range(len(ctrl)), 2):
        if float(np.linalg.norm(dst[a] - dst[b])) < _DUPLICATE_M:
            raise DegenerateGeometryError(
                f"control GCPs {ctrl[a].name} and {ctrl[b].name} have the same local position "
                f"{dst[a].round(3).tolist()}: one point measured twice? remove or correct one"
            )
    s = principal_spread(dst)
    if s[1] <= opt.collinear_ratio * s[0]:
        raise DegenerateGeometryError(
            f"the {len(ctrl)} control GCPs lie on a line (RMS spread {s[0]:.3f} × {s[1]:.4f} m): "
            "a similarity cannot fix the rotation about it; add a GCP off the line"
        )


@dataclass(frozen=True, eq=False)
class _Fit:
    sim: Similarity
    src_mean: FloatArray
    radius: float
    jac: FloatArray  # (3n, k) residuals in well-scaled parameters (7; 5 levelled; −1 with fixed scale)
    prior: FloatArray  # (k, k) information of the level prior in the units of jac (zeros: none)
    condition: float
    levelled: bool = False
    fixed_scale: bool = False

    def point_jac(self, x: FloatArray) -> FloatArray:
        y = self.sim.scale * self.sim.rotation @ (x - self.src_mean)
        return _point_jac(y, self.radius, self.levelled, self.fixed_scale)


def _point_jac(y: FloatArray, radius: float, levelled: bool = False, fixed_scale: bool = False) -> FloatArray:
    """∂(s R x + t)/∂(δω·r, δln s·r, δt) at ``y = s R (x - x̄)`` (rotation R ← exp([δω]×) R).

    Levelled: the rotation is about Z only, ``δω = (0, 0, δκ)``; fixed scale: no δln s.
    """
    if levelled:
        rot = np.array([[-y[1]], [y[0]], [0.0]]) / radius
    else:
        rot = -np.array([[0.0, -y[2], y[1]], [y[2], 0.0, -y[0]], [-y[1], y[0], 0.0]]) / radius
    scale = [] if fixed_scale else [y[:, None] / radius]
    return np.hstack([rot, *scale, np.eye(3)])


def _fit(
    src: FloatArray,
    dst: FloatArray,
    levelled: bool = False,
    fixed_scale: bool = False,
    tilt_weight_m2: float = 0.0,
) -> _Fit:
    """Least-squares similarity dst ≈ s R src + t (Umeyama; R about Z only if levelled; s = 1 if fixed).

    Levelled with ``tilt_weight_m2`` > 0: the tilts are free too, and the cost gains
    ``tilt_weight_m2 · (ωx² + ωy²)`` (the weight is (σ_point / σ_level)², m²; ω the
    tilt of the model's vertical in the local frame, radians), solved by Gauss–Newton
    from the levelled solution.
    """
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    if levelled:
        # rotation about Z from the plan coordinates; the scale from all three axes
        r = np.eye(3)
        r[:2, :2] = fit_similarity(a[:, :2], b[:, :2], with_scale=False).rotation
        s = 1.0 if fixed_scale else scale_given_rotation(a, b, r)
    else:
        closed = fit_similarity(a, b, with_scale=not fixed_scale)
        r, s = closed.rotation, closed.scale
    tilted = levelled and tilt_weight_m2 > 0
    shift = np.zeros(3)
    if tilted:
        r, s, shift = _tilt_refine(a, b, r, s, fixed_scale, tilt_weight_m2)
    sim = Similarity(s, r, md + shift - s * r @ ms)
    y = s * a @ r.T
    radius = float(np.sqrt((y**2).sum(axis=1).mean())) or 1.0
    jac = np.vstack([_point_jac(yi, radius, levelled and not tilted, fixed_scale) for yi in y])
    prior = np.zeros((jac.shape[1], jac.shape[1]))
    if tilted:
        prior[0, 0] = prior[1, 1] = tilt_weight_m2 / radius**2
    normal = jac.T @ jac + prior
    cond = float(np.sqrt(np.linalg.cond(normal)))
    return _Fit(sim, ms, radius, jac, prior, cond, levelled and not tilted, fixed_scale)


def level_tilt_rad(rotation: FloatArray) -> FloatArray:
    """Tilt of the model's vertical in the local frame: (ωx, ωy), radians, about local X and Y.

    For ``R = exp([ω]×) R_z(κ)`` the model's vertical ``R·e_z`` is ``(ωy, −ωx, 1)`` to first
    order; 0 for a registration about the vertical only.
    """
    return np.array([-rotation[1, 2], rotation[0, 2]], dtype=np.float64)


def _tilt_refine(
    a: FloatArray, b: FloatArray, r: FloatArray, s: float, fixed_scale: bool, weight_m2: float
) -> tuple[FloatArray, float, FloatArray]:
    """Gauss–Newton on ``b ≈ s R a + shift`` (centred points) with the level prior; (R, s, shift)."""
    shift = np.zeros(3)
    for _ in range(8):
        y = s * a @ r.T
        res = (y + shift - b).ravel()
        jac = np.vstack([_point_jac(yi, 1.0, False, fixed_scale) for yi in y])
        tilt = level_tilt_rad(r)
        rows = np.zeros((2, jac.shape[1]))
        rows[0, 0] = rows[1, 1] = math.sqrt(weight_m2)
        step = np.linalg.lstsq(
            np.vstack([jac, rows]), -np.concatenate([res, math.sqrt(weight_m2) * tilt]), rcond=None
        )[0]
        r = np.asarray(Rotation.from_rotvec(step[:3]).as_matrix() @ r, dtype=np.float64)
        if not fixed_scale:
            s *= math.exp(step[3])
        shift = shift + step[-3:]
        if np.abs(step[:3]).max() < 1e-12:
            break
    return r, s, shift


def _spread_ok(p: FloatArray, ratio: float) -> bool:
    s = principal_spread(p)
    return bool(s[0] > 0 and s[1] > ratio * s[0])


@dataclass(frozen=True, eq=False)
class _Problem:
    src: FloatArray  # (n, 3) control GCPs in the model's frame
    dst: FloatArray  # (n, 3) their local coordinates
    cov: FloatArray  # (n, 3, 3) triangulation covariances, model units², at the estimated pixel σ
    opt: RegisterOptions
    tilt_weight_m2: float = 0.0  # (σ_point / σ_level)² of a levelled registration's tilt prior

    def fit(self, idx: NDArray[np.intp] | list[int]) -> _Fit:
        """The similarity of the controls ``idx`` under the options."""
        return _fit(
            self.src[idx], self.dst[idx], self.opt.levelled, self.opt.fixed_scale, self.tilt_weight_m2
        )

    def noise(self, fit: _Fit, idx: NDArray[np.intp] | int) -> FloatArray:
        """Covariance of the residuals at ``idx`` under ``fit``, local m², shape (..., 3, 3)."""
        sr = fit.sim.scale * fit.sim.rotation
        c = np.einsum("ij,...jk,lk->...il", sr, self.cov[idx], sr)
        return np.asarray(c + np.eye(3) * self.opt.local_sigma_m**2, dtype=np.float64)


def _tilt_weight(pb: _Problem) -> float:
    """Weight of the level prior: (mean vertical σ of a control GCP / σ of the level)², m²."""
    if not (pb.opt.levelled and pb.opt.level_sigma_rad > 0):
        return 0.0
    every = np.arange(len(pb.src))
    var_z = float(pb.noise(pb.fit(every), every)[:, 2, 2].mean())
    return var_z / pb.opt.level_sigma_rad**2


def _pixel_sigma(gcps: Sequence[TriangulatedGcp]) -> float:
    """Pooled σ of an image observation, pixels, from the GCPs' reprojection errors."""
    sse = sum(g.rms_error_px**2 * g.n_views for g in gcps if math.isfinite(g.rms_error_px))
    dof = sum(2 * g.n_views - 3 for g in gcps if math.isfinite(g.rms_error_px))
    return math.sqrt(sse / dof) if dof > 0 else math.nan


def _model_covariances(
    gcps: Sequence[TriangulatedGcp], pixel_sigma: float, opt: RegisterOptions
) -> FloatArray:
    out = np.zeros((len(gcps), 3, 3))
    if not opt.use_triangulation_covariance:
        return out
    for k, g in enumerate(gcps):
        c = np.asarray(g.covariance_m2, dtype=np.float64)
        if np.isfinite(c).all() and math.isfinite(pixel_sigma):
            out[k] = c * (pixel_sigma / g.pixel_sigma_px) ** 2
    return out


def _ransac(pb: _Problem) -> tuple[BoolArray, tuple[float, float]]:
    """Consensus of the best triplet (truncated quadratic cost) and the robust scales of its fit."""
    src, dst, opt = pb.src, pb.dst, pb.opt
    n = len(src)
    triplets = list(itertools.combinations(range(n), 3))
    if len(triplets) > opt.max_triplets:
        rng = np.random.default_rng(opt.seed)
        pick = np.sort(rng.choice(len(triplets), opt.max_triplets, replace=False))
        triplets = [triplets[i] for i in pick]
    thr2 = opt.ransac_threshold_m**2
    best_cost, best_set = math.inf, np.ones(n, dtype=bool)
    best_idx: tuple[int, ...] = tuple(range(3))
    for tri in triplets:
        idx = list(tri)
        if not (_spread_ok(dst[idx], opt.collinear_ratio) and _spread_ok(src[idx], opt.collinear_ratio)):
            continue
        fit = pb.fit(idx)
        r2 = ((fit.sim.apply(src) - dst) ** 2).sum(axis=1)
        cost = float(np.minimum(r2, thr2).sum())
        if cost < best_cost:
            best_cost, best_set, best_idx = cost, r2 < thr2, tri
    consensus = best_set.copy()
    if consensus.sum() < 3:
        consensus[:] = False
        consensus[list(best_idx)] = True
    res = pb.fit(np.flatnonzero(consensus)).sim.apply(src) - dst
    sp = robust_sigma(res[:, :2], opt.local_sigma_m)
    sz = robust_sigma(res[:, 2], opt.local_sigma_m)
    return consensus, (sp, sz)


def _deleted(pb: _Problem, fit_idx: NDArray[np.intp], j: int) -> tuple[FloatArray, float] | None:
    """Residual of control ``j`` under the similarity of ``fit_idx``, and its test statistic.

    The residual's covariance is the point's noise (its triangulation covariance in the
    local frame plus ``local_sigma_m``², times the variance factor of the fit when that
    exceeds 1) plus the fit's own uncertainty at the point (sandwich covariance of the
    unweighted least-squares parameters). The variance factor's degrees of freedom are
    the redundancy of the fit's observations (:func:`damwatch.adjustment.redundancy_numbers`:
    ``3m − k`` without a level prior, a little more with one). The statistic is the
    residual's Mahalanobis length over the χ²₃ limit (σ a priori: Baarda's test), so that
    > 1 rejects the point. ``None`` when the others cannot determine a similarity.
    """
    src, dst, opt = pb.src, pb.dst, pb.opt
    if len(fit_idx) < 3 or not (
        _spread_ok(dst[fit_idx], opt.collinear_ratio) and _spread_ok(src[fit_idx], opt.collinear_ratio)
    ):
        return None
    fit = pb.fit(fit_idx)
    noise = pb.noise(fit, fit_idx)  # (m, 3, 3)
    r = fit.sim.apply(src[fit_idx]) - dst[fit_idx]
    dof = float(redundancy_numbers(fit.jac, fit.prior).sum())
    chi = float(np.einsum("ni,ni->", r, np.linalg.solve(noise, r[:, :, None])[:, :, 0]))
    factor = max(1.0, chi / dof) if dof > 1e-9 else 1.0
    a = np.linalg.pinv(fit.jac.T @ fit.jac + fit.prior)
    blocks = fit.jac.reshape(len(fit_idx), 3, fit.jac.shape[1])
    # the level prior's pseudo-observation has the variance σ_point² = tilt_weight · σ_level²
    prior_var = pb.tilt_weight_m2 * pb.opt.level_sigma_rad**2
    b = np.einsum("nia,nij,njb->ab", blocks, noise * factor, blocks) + fit.prior * prior_var
    jx = fit.point_jac(src[j])
    cov = jx @ a @ b @ a @ jx.T + pb.noise(fit, j) * factor
    e = fit.sim.apply(src[j][None, :])[0] - dst[j]
    return e, mahalanobis(e, cov) / snooping_limit(opt.outlier_k, 3)


def _snoop(pb: _Problem, start: BoolArray) -> BoolArray:
    """Data snooping from the RANSAC consensus: drop the worst failing control, re-admit passing ones."""

    def statistic(fit_idx: NDArray[np.intp], j: int) -> float | None:
        tested = _deleted(pb, fit_idx, j)
        return None if tested is None else tested[1]

    return snoop(len(pb.src), statistic, min_kept=3, keep=start, readmit=True)


# ============================================================================ helpers
def _clean(v: Any) -> Any:
    if isinstance(v, list):
        return [_clean(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)


def _arr(v: Any, shape: tuple[int, ...]) -> FloatArray:
    if v is None:
        return np.full(shape, np.nan)
    a = np.array(_nan_none(v), dtype=np.float64)
    return a.reshape(shape)


def _nan_none(v: Any) -> Any:
    if isinstance(v, list):
        return [_nan_none(x) for x in v]
    return math.nan if v is None else v
