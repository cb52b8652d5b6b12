"""Residual report in the form surveyors know from Metashape and ODM.

Residuals are *transformed minus given*: dX = X(fit) - X(given), metres. Per point:
dX, dY, dZ, planar ``√(dX² + dY²)``, 3-D. Summaries per group — the control pairs
used, the check pairs, and the control pairs scored leave-one-out — give mean, standard
deviation and RMSE per axis, planar and 3-D RMSE, CE90 (the 90th percentile of planar
error) and LE90 (the 90th percentile of |dZ|). Outliers are listed, never summarised.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from damwatch.transform.pairs import ControlPairs

__all__ = ["ResidualReport", "build_report", "sigma0_mm", "summarise"]

FloatArray = NDArray[np.float64]

SUMMARY_COLUMNS = (
    "group",
    "n",
    "mean_dX_m",
    "mean_dY_m",
    "mean_dZ_m",
    "std_dX_m",
    "std_dY_m",
    "std_dZ_m",
    "rmse_X_m",
    "rmse_Y_m",
    "rmse_Z_m",
    "rmse_planar_m",
    "rmse_3d_m",
    "ce90_m",
    "le90_m",
    "max_planar_m",
    "max_abs_dZ_m",
)


def summarise(group: str, d: FloatArray) -> dict[str, Any]:
    """Summary statistics of residuals ``d`` of shape (n, 3), metres (NaN rows dropped)."""
    d = d[np.isfinite(d).all(axis=1)]
    n = len(d)
    row: dict[str, Any] = {"group": group, "n": n}
    if n == 0:
        return row | dict.fromkeys(SUMMARY_COLUMNS[2:], math.nan)
    planar = np.hypot(d[:, 0], d[:, 1])
    mean = d.mean(axis=0)
    std = d.std(axis=0, ddof=1) if n > 1 else np.full(3, math.nan)
    rmse = np.sqrt((d**2).mean(axis=0))
    for i, ax in enumerate("XYZ"):
        row[f"mean_d{ax}_m"] = float(mean[i])
        row[f"std_d{ax}_m"] = float(std[i])
        row[f"rmse_{ax}_m"] = float(rmse[i])
    row["rmse_planar_m"] = float(np.sqrt((planar**2).mean()))
    row["rmse_3d_m"] = float(np.sqrt((d**2).sum(axis=1).mean()))
    row["ce90_m"] = float(np.percentile(planar, 90))
    row["le90_m"] = float(np.percentile(np.abs(d[:, 2]), 90))
    row["max_planar_m"] = float(planar.max())
    row["max_abs_dZ_m"] = float(np.abs(d[:, 2]).max())
    return row


@dataclass(frozen=True)
class ResidualReport:
    """Residuals of a fitted transform at every pair.

    Attributes
    ----------
    points : DataFrame
        One row per pair: ``name, role, status`` (control, check or outlier),
        ``dX_m, dY_m, dZ_m, planar_m, d3_m`` and leave-one-out ``loo_dX_m …
        loo_planar_m`` (NaN where not computed).
    summary : DataFrame
        One row per group (``control``, ``check``, ``control_loo``) with the columns
        of :data:`SUMMARY_COLUMNS`.
    condition : dict
        Condition number of each sub-fit (``plane``, ``height`` or ``helmert``),
        computed on well-scaled parameters: near 1 is ideal, above ~1e6 degenerate.
    n_params : int
        Number of fitted parameters.
    sigma0_m : tuple of float
        A-posteriori standard deviations of unit weight over the control pairs used,
        (planar component, vertical), metres; NaN without redundancy.
    robust_sigma_m : tuple of float
        Robust (MAD) planar-component and vertical scales of the first pass, metres.
    """

    points: pd.DataFrame
    summary: pd.DataFrame
    condition: dict[str, float]
    n_params: int
    sigma0_m: tuple[float, float]
    robust_sigma_m: tuple[float, float]

    def group(self, name: str) -> dict[str, Any]:
        """The summary row of one group as a dict."""
        rows = self.summary[self.summary["group"] == name]
        if rows.empty:
            raise KeyError(f"no summary group {name!r}; groups: {self.summary['group'].tolist()}")
        return {str(k): v for k, v in rows.iloc[0].to_dict().items()}

    @property
    def outliers(self) -> list[str]:
        """Names of the pairs flagged as outliers."""
        return [str(n) for n in self.points.loc[self.points["status"] == "outlier", "name"]]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (NaN becomes ``None``)."""

        def clean(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
            return [
                {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()}
                for r in records
            ]

        return {
            "points": clean(self.points.to_dict(orient="records")),  # type: ignore[arg-type]
            "summary": clean(self.summary.to_dict(orient="records")),  # type: ignore[arg-type]
            "condition": self.condition,
            "n_params": self.n_params,
            "sigma0_m": [None if not math.isfinite(v) else v for v in self.sigma0_m],
            "robust_sigma_m": list(self.robust_sigma_m),
            "outliers": self.outliers,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ResidualReport:
        """Inverse of :meth:`to_dict`."""
        s0 = data.get("sigma0_m") or [None, None]
        rs = data.get("robust_sigma_m", [math.nan, math.nan])
        return cls(
            points=pd.DataFrame(data["points"]).astype({"name": str}, errors="ignore").fillna(value=np.nan),
            summary=pd.DataFrame(data["summary"]).fillna(value=np.nan),
            condition={str(k): float(v) for k, v in data.get("condition", {}).items()},
            n_params=int(data.get("n_params", 0)),
            sigma0_m=(_num(s0[0]), _num(s0[1])),
            robust_sigma_m=(float(rs[0]), float(rs[1])),
        )

    def format_table(self, *, include_checks: bool = True) -> str:
        """The report as fixed-width text: points, then summaries, in millimetres.

        With ``include_checks=False`` only control pairs and outliers are listed
        one by one; check pairs still appear in the summary.
        """
        mm = 1000.0
        lines = [
            f"{'name':<14}{'status':<9}{'dX mm':>9}{'dY mm':>9}{'dZ mm':>9}{'XY mm':>9}"
            f"{'3D mm':>9}{'LOO XY':>9}{'LOO dZ':>9}",
        ]
        for r in self.points.to_dict(orient="records"):
            if r["status"] == "check" and not include_checks:
                continue
            d = [float(r[c]) * mm for c in ("dX_m", "dY_m", "dZ_m", "planar_m", "d3_m")]
            loo = [float(r[c]) * mm for c in ("loo_planar_m", "loo_dZ_m")]
            loo_txt = "".join(f"{v:9.1f}" if math.isfinite(v) else " " * 9 for v in loo)
            lines.append(
                f"{str(r['name'])[:13]:<14}{r['status']:<9}" + "".join(f"{v:9.1f}" for v in d) + loo_txt
            )
        lines.append("")
        lines.append(
            f"{'group':<14}{'n':>4}{'RMSE X':>9}{'RMSE Y':>9}{'RMSE Z':>9}{'RMSE XY':>9}"
            f"{'RMSE 3D':>9}{'CE90':>9}{'LE90':>9}   (mm)"
        )
        cols = ("rmse_X_m", "rmse_Y_m", "rmse_Z_m", "rmse_planar_m", "rmse_3d_m", "ce90_m", "le90_m")
        for g in self.summary.to_dict(orient="records"):
            if int(g["n"]) == 0:
                continue
            lines.append(
                f"{g['group']:<14}{int(g['n']):>4}" + "".join(f"{float(g[c]) * mm:9.1f}" for c in cols)
            )
        cond = ", ".join(f"{k} {v:.3g}" for k, v in self.condition.items())
        lines.append("")
        s0 = sigma0_mm(self.sigma0_m)
        lines.append(f"parameters {self.n_params}; sigma0 planar/vertical {s0}; condition: {cond}")
        if self.outliers:
            lines.append(f"outliers (not used): {', '.join(self.outliers)}")
        return "\n".join(lines)


def sigma0_mm(sigma0_m: Sequence[float | None]) -> str:
    """σ₀ (plan, height) in millimetres to 0.1 mm, ``n/a`` where unknown.

    >>> sigma0_mm([0.003378, None])
    '3.4 / n/a mm'
    """
    return (
        " / ".join("n/a" if v is None or not math.isfinite(v) else f"{1000.0 * v:.1f}" for v in sigma0_m)
        + " mm"
    )


def build_report(
    pairs: ControlPairs,
    residuals_m: FloatArray,
    *,
    outlier: NDArray[np.bool_],
    loo_residuals: FloatArray,
    condition: dict[str, float],
    n_params: int,
    sigma0_m: tuple[float, float],
    robust_sigma_m: tuple[float, float],
) -> ResidualReport:
    """Assemble the report.

    Parameters
    ----------
    pairs
        All pairs, shape n.
    residuals_m
        Transformed minus given, (n, 3) metres.
    outlier
        (n,) control pairs left out of the final fit.
    loo_residuals
        (n, 3) leave-one-out residuals, NaN where not computed.
    condition, n_params, sigma0_m, robust_sigma_m
        From the fit, see :class:`ResidualReport`.
    """
    status = np.where(outlier, "outlier", pairs.role)
    planar = np.hypot(residuals_m[:, 0], residuals_m[:, 1])
    points = pd.DataFrame(
        {
            "name": pairs.name.astype(str),
            "role": pairs.role.astype(str),
            "status": status.astype(str),
            "dX_m": residuals_m[:, 0],
            "dY_m": residuals_m[:, 1],
            "dZ_m": residuals_m[:, 2],
            "planar_m": planar,
            "d3_m": np.linalg.norm(residuals_m, axis=1),
            "loo_dX_m": loo_residuals[:, 0],
            "loo_dY_m": loo_residuals[:, 1],
            "loo_dZ_m": loo_residuals[:, 2],
            "loo_planar_m": np.hypot(loo_residuals[:, 0], loo_residuals[:, 1]),
        }
    )
    used = status == "control"
    summary = pd.DataFrame(
        [
            summarise("control", residuals_m[used]),
            summarise("check", residuals_m[status == "check"]),
            summarise("control_loo", loo_residuals[used]),
        ],
        columns=list(SUMMARY_COLUMNS),
    )
    return ResidualReport(points, summary, condition, n_params, sigma0_m, robust_sigma_m)


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)
