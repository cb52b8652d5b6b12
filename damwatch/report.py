"""One self-contained HTML page per dam and epoch: what the inspection found.

The page reads the inspection's own files (:class:`damwatch.dataset.EpochRun`) and embeds
everything it shows — figures as PNG data URIs, the 3D view with plotly.js inlined — so
that it opens offline and can be mailed as one file. Sections: the run (every stage's
status), the GCP residuals (the paper's Table 6 form: the registration's GCPs, control
and check), the transform's parameters and accuracy, the people located with thumbnails
from their images, a plan view of the fence zones, people, alerts and seepage, the seepage
anomalies and their trend, the cloud against the laser scan, and the cloud in 3D with the
targets. A stage that did not run is shown as such, with its reason.
"""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from damwatch.damconfig import DamConfig
from damwatch.dataset import EpochData, EpochRun, InspectionOutputs
from damwatch.plots import figure
from damwatch.run_summary import stage_rows
from damwatch.transform.report import sigma0_mm

__all__ = ["MAX_3D_POINTS", "MAX_THUMBNAILS", "render_report", "write_report"]

MAX_THUMBNAILS = 24
"""People shown with a thumbnail at most (the most confident first)."""
MAX_3D_POINTS = 30_000
"""Cloud points in the 3D view at most (a regular thinning of the cloud)."""
_RULE_COLOURS = {"alarm": "#d62728", "warn": "#ff7f0e", "allowed": "#2ca02c"}
_SEEPAGE_STYLE = {  # anomaly status → legend label, colour
    "alarm": ("seepage (alarm)", "#1f77b4"),
    "unconfirmed": ("cold, one view only (unconfirmed)", "#9edae5"),
    "other": ("cold, no alarm (off the dam, excluded)", "0.6"),
}
_THUMB_PX = 96


def _read_json(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    doc: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return doc


def _read_csv(path: Path) -> pd.DataFrame:
    return pd.read_csv(path) if path.is_file() else pd.DataFrame()


def _png_uri(data: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _img(data: bytes, alt: str, width: int | None = None) -> str:
    size = f' width="{width}"' if width else ""
    return f'<img src="{_png_uri(data)}" alt="{html.escape(alt)}"{size}>'


def _table(frame: pd.DataFrame, digits: int = 3) -> str:
    """An HTML table; floats to ``digits`` decimals, a column with no value at all left out."""
    if frame.empty:
        return "<p class=note>none</p>"
    shown = frame.dropna(axis=1, how="all").copy()
    for c in shown.columns:
        if pd.api.types.is_float_dtype(shown[c]):
            shown[c] = shown[c].map(lambda v: "" if pd.isna(v) else f"{v:.{digits}f}")
    return str(shown.to_html(index=False, escape=True, border=0, classes="t"))


def _stages(summary: dict[str, Any]) -> str:
    rows = [{"stage": n, "status": st, "detail": d} for n, st, d in stage_rows(summary)]
    return _table(pd.DataFrame(rows))


def _gcp_residuals(registration: dict[str, Any] | None) -> str:
    if registration is None or "registration" not in registration:
        why = (
            "no registration.json"
            if registration is None
            else registration.get("note", "aligned to GNSS only")
        )
        return f"<p class=note>no GCP registration: {html.escape(str(why))}</p>"
    points = pd.DataFrame(registration["registration"]["report"]["points"])
    cols = [c for c in ("name", "role", "status", "dX_m", "dY_m", "dZ_m", "planar_m", "d3_m") if c in points]
    return _table(points[cols])


def _transform(doc: dict[str, Any] | None, source: str) -> str:
    if doc is None:
        return "<p class=note>no transform</p>"
    params = pd.DataFrame([{"parameter": k, "value": v} for k, v in doc.get("parameters", {}).items()])
    summary = pd.DataFrame(doc.get("report", {}).get("summary", []))
    s0 = doc.get("report", {}).get("sigma0_m")
    head = (
        f"<p>{html.escape(doc.get('model', '?'))} in {html.escape(str(doc.get('crs', {}).get('srs', '?')))}"
    )
    head += f"; {html.escape(source)}; σ₀ (plan / height) = {sigma0_mm(s0 or [None, None])}</p>"
    return head + _table(params, 9) + _table(summary)


def _thumbnails(flight: EpochData, targets: pd.DataFrame) -> str:
    import cv2

    people = targets[(targets.get("kind") == "person") & targets["u_px"].notna()] if len(targets) else targets
    if people.empty:
        return "<p class=note>no people located</p>"
    if "score" in people:
        people = people.sort_values("score", ascending=False, na_position="last")
    cells = []
    for row in people.head(MAX_THUMBNAILS).to_dict("records"):
        image = cv2.imread(str(flight.rgb_image(str(row["image"]))))
        if image is None:
            continue
        h, w = image.shape[:2]
        u, v, r = int(row["u_px"]), int(row["v_px"]), _THUMB_PX // 2
        crop = image[max(v - 3 * r // 2, 0) : min(v + r // 2, h), max(u - r, 0) : min(u + r, w)]
        if crop.size == 0:
            continue
        ok, png = cv2.imencode(".png", crop)
        if not ok:
            continue
        caption = f"{row['target_id']} · X {row['X']:.1f} Y {row['Y']:.1f} m · {row['method']}"
        cells.append(
            f"<figure>{_img(png.tobytes(), caption)}<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    more = len(people) - MAX_THUMBNAILS
    tail = f"<p class=note>… and {more} more (targets.csv)</p>" if more > 0 else ""
    return "<div class=thumbs>" + "".join(cells) + "</div>" + tail


def _plan(
    cfg: DamConfig, targets: pd.DataFrame, alerts: pd.DataFrame, seepage: dict[str, Any] | None
) -> bytes:
    with figure() as (fig, ax):
        fig.set_size_inches(7.0, 5.5)
        if cfg.footprint:
            xy = np.array([*cfg.footprint, cfg.footprint[0]])
            ax.plot(xy[:, 0], xy[:, 1], color="0.3", lw=1.0, label="dam footprint")
        for zone in cfg.fence_zones:
            xy = np.array([*zone.polygon, zone.polygon[0]])
            colour = _RULE_COLOURS.get(zone.rule, "0.5")
            ax.fill(xy[:, 0], xy[:, 1], color=colour, alpha=0.12)
            ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=0.8)
            ax.annotate(zone.name, xy.mean(axis=0), fontsize=7, color=colour, ha="center")
        labelled: set[str] = set()
        for feature in (seepage or {}).get("features", []):
            ring = np.array(feature["geometry"]["coordinates"][0])
            status = str(feature["properties"].get("status"))
            kind = status if status in _SEEPAGE_STYLE else "other"
            label, colour = _SEEPAGE_STYLE[kind]
            ax.fill(
                ring[:, 0], ring[:, 1], color=colour, alpha=0.6, label=None if kind in labelled else label
            )
            labelled.add(kind)
        if len(targets):
            people = targets[targets["kind"] == "person"]
            ax.scatter(people["X"], people["Y"], s=10, color="k", label=f"people located ({len(people)})")
        if len(alerts):
            inside = alerts[alerts["status"] == "inside"]
            ax.scatter(
                inside["X"], inside["Y"], s=40, facecolors="none", edgecolors="#d62728", label="alerts"
            )
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("X (m, dam frame)")
        ax.set_ylabel("Y (m, dam frame)")
        ax.legend(loc="best", fontsize=7)
        buffer = io.BytesIO()
        fig.tight_layout()
        fig.savefig(buffer, format="png")
    return buffer.getvalue()


def _figures(paths: list[Path]) -> str:
    shown = [_img(p.read_bytes(), p.stem, 640) for p in sorted(paths) if p.suffix == ".png"]
    return "".join(shown) or "<p class=note>no figures</p>"


def _compare(doc: dict[str, Any] | None) -> str:
    """Overall statistics of each distance: the GNSS-only (before) and registered (after)
    clouds of an sfm run, or the one cloud given."""
    if doc is None:
        return ""
    runs = {k: doc[k] for k in ("before", "after") if isinstance(doc.get(k), dict)} or {"cloud": doc}
    keep = ("n_points", "mean_m", "median_m", "rms_m", "p95_m", "share_within_0.10_m")
    rows = []
    for label, run in runs.items():
        for distance in ("c2c", "signed", "m3c2"):
            stats = run.get(distance)
            overall = stats.get("overall") if isinstance(stats, dict) else None
            if isinstance(overall, dict):
                rows.append({"cloud": label, "distance": distance} | {k: overall.get(k) for k in keep})
    return _table(pd.DataFrame(rows))


def _view_3d(points: NDArray[np.float64], colours: NDArray[np.uint8], targets: pd.DataFrame) -> str:
    import plotly.graph_objects as go

    if len(points) > MAX_3D_POINTS:
        keep = np.linspace(0, len(points) - 1, MAX_3D_POINTS).astype(np.int64)
        points, colours = points[keep], colours[keep] if len(colours) else colours
    colour = [f"rgb({r},{g},{b})" for r, g, b in colours] if len(colours) else "#888888"
    traces = [
        go.Scatter3d(
            x=points[:, 0], y=points[:, 1], z=points[:, 2], mode="markers", name="SfM cloud",
            marker={"size": 1.5, "color": colour},
        )
    ]  # fmt: skip
    if len(targets):
        people = targets[targets["kind"] == "person"]
        traces.append(
            go.Scatter3d(
                x=people["X"], y=people["Y"], z=people["Z"], mode="markers", name="people",
                marker={"size": 4, "color": "#d62728"}, text=people["target_id"],
            )
        )  # fmt: skip
    fig = go.Figure(traces)
    fig.update_layout(
        scene={"aspectmode": "data", "xaxis_title": "X (m)", "yaxis_title": "Y (m)", "zaxis_title": "Z (m)"},
        margin={"l": 0, "r": 0, "t": 0, "b": 0},
        height=520,
    )
    return str(fig.to_html(full_html=False, include_plotlyjs=True))


_STYLE = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;color:#222}
h1{font-size:1.5em}h2{font-size:1.15em;border-bottom:1px solid #ccc;margin-top:1.8em}
table.t{border-collapse:collapse;font-size:0.85em}table.t td,table.t th{padding:2px 8px;
border-bottom:1px solid #eee;text-align:left}.note{color:#777}.thumbs{display:flex;flex-wrap:wrap}
figure{margin:4px;font-size:0.7em;width:140px}figure img{width:96px;image-rendering:pixelated}
.partial{color:#b00}
"""


def render_report(
    flight: EpochData,
    run: EpochRun,
    dam: InspectionOutputs,
    cfg: DamConfig,
    *,
    summary: dict[str, Any] | None = None,
    cloud: Any = None,
) -> str:
    """The page's HTML, from the inspection's files.

    Parameters
    ----------
    flight
        The flight's folder (its images give the thumbnails).
    run, dam
        The epoch's inspection folder and the dam's (the trend).
    cfg
        The dam's configuration (fence zones, footprint).
    summary
        The inspection's summary (``inspection.json``'s contents), read from ``run.summary``
        when ``None``.
    cloud
        The SfM cloud in the dam frame (:class:`damwatch.clouds.io.Cloud`), read from
        ``run.sfm.cloud`` when ``None`` and the file exists.
    """
    summary = summary or _read_json(run.summary)
    if summary is None:
        raise FileNotFoundError(f"{run.summary}: no inspection here; run `damwatch run` first")
    targets = _read_csv(run.localise.table("targets", ".csv"))
    alerts = _read_csv(run.localise.table("alerts", ".csv"))
    seepage_geo = _read_json(run.thermal.anomalies_geojson)
    if cloud is None and run.sfm.cloud.is_file():
        from damwatch.clouds.io import read_cloud

        cloud = read_cloud(run.sfm.cloud)
    status = summary["status"]
    title = f"{cfg.name} — inspection of {summary['epoch']}"
    parts = [
        f"<!doctype html><html lang=en><head><meta charset=utf-8><title>{html.escape(title)}</title>",
        f"<style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>",
        f"<p class={'partial' if status != 'complete' else 'ok'}>status: <b>{html.escape(status)}</b>"
        f" · {summary['seconds']} s · transform: {html.escape(summary['transform_source'])}</p>",
        "<h2>The run</h2>",
        _stages(summary),
        "<h2>GCP residuals (registration, dam frame)</h2>",
        _gcp_residuals(_read_json(run.sfm.registration)),
        "<h2>Transform</h2>",
        _transform(_read_json(Path(summary["transform"])), summary["transform_source"]),
        "<h2>People located</h2>",
        _thumbnails(flight, targets),
        "<h2>Plan: fence zones, people, alerts, seepage</h2>",
        _img(_plan(cfg, targets, alerts, seepage_geo), "plan view"),
        "<h2>Seepage anomalies</h2>",
        _table(_read_csv(run.thermal.anomalies_csv)),
        _figures(list(dam.trend.figure("series").parent.glob("*.png"))),
        "<h2>SfM cloud against the laser scan</h2>",
        _compare(_read_json(run.compare.summary)),
        _figures(list(run.compare.figure("histogram").parent.glob("*.png"))),
        "<h2>3D view</h2>",
        _view_3d(cloud.points_m, cloud.colours, targets)
        if cloud is not None
        else "<p class=note>no cloud</p>",
        "</body></html>",
    ]
    return "\n".join(parts)


def write_report(
    flight: EpochData, run: EpochRun, dam: InspectionOutputs, cfg: DamConfig, summary: dict[str, Any]
) -> Path:
    """Write :func:`render_report`'s page to ``dam.report(epoch)``; return its path."""
    from damwatch.atomic import atomic_file

    text = render_report(flight, run, dam, cfg, summary=summary)
    page = dam.report(run.path.name)
    with atomic_file(page) as fh:
        fh.write(text.encode("utf-8"))
    return page
