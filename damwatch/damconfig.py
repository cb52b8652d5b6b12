"""The dam configuration file, ``dam.yaml``, validated as strictly as ``params.yaml``.

Example
-------
.. code-block:: yaml

    name: case1
    projection: auto            # or EPSG:4544, a PROJ string, or {lon_0: 105, ...}
    height_reference: local dam datum (Z = h + anomaly)
    gcp_file: gcps.csv          # relative to this file; must stay inside its folder
    fence_zones:
      - name: crest road
        rule: allowed
        polygon: [[-40, -3], [40, -3], [40, 3], [-40, 3]]
      - name: downstream slope
        rule: alarm
        polygon: [[-40, 3], [40, 3], [40, 40], [-40, 40]]
        z_max_m: 20
    footprint: [[-40, -35], [40, -35], [40, 36], [-40, 36]]   # the dam body in plan (thermal)
    exclusion_zones:            # cold there is not seepage (thermal): e.g. the drainage channel
      - name: toe drain
        polygon: [[-60, 36], [60, 36], [60, 42], [-60, 42]]
    schedule: "0 9 * * 1"       # cron: Mondays 09:00
    data: /srv/dams/case1       # its flights (epochs/<id>/…): absolute, or below this file (the default)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from damwatch.errors import ConfigError
from damwatch.params import format_validation_error, read_yaml

__all__ = ["DamConfig", "ExclusionZone", "FenceZone", "TmercSpec", "load_dam_config"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TmercSpec(_Strict):
    """Explicit transverse-Mercator parameters (degrees, metres)."""

    lon_0: float = Field(ge=-180, le=180)
    lat_0: float = Field(0.0, ge=-90, le=90)
    k: float = Field(1.0, gt=0.9, lt=1.1)
    x_0: float = 500000.0
    y_0: float = 0.0
    ellps: str = "GRS80"


class FenceZone(_Strict):
    """A hazard (or allowed) zone of the electronic fence, in local X/Y metres.

    Attributes
    ----------
    name
        What a dam engineer calls it ("downstream slope").
    rule
        ``allowed``, ``warn`` or ``alarm``.
    polygon
        Vertices ``[[X, Y], …]``, at least three; closing the ring is optional.
    z_min_m, z_max_m
        Optional height band, local Z metres.
    """

    name: str = Field(min_length=1)
    rule: Literal["allowed", "warn", "alarm"]
    polygon: list[tuple[float, float]] = Field(min_length=3)
    z_min_m: float | None = None
    z_max_m: float | None = None

    @model_validator(mode="after")
    def _valid_polygon(self) -> Self:
        _check_polygon(f"zone '{self.name}'", self.polygon)
        if self.z_min_m is not None and self.z_max_m is not None and self.z_min_m >= self.z_max_m:
            raise ValueError(f"zone '{self.name}': z_min_m must be below z_max_m")
        return self


def _check_polygon(name: str, polygon: list[tuple[float, float]]) -> None:
    from shapely import Polygon
    from shapely.validation import explain_validity

    ring = list(polygon)
    if ring[0] == ring[-1]:
        ring = ring[:-1]
    if len(ring) < 3:
        raise ValueError(f"{name}: a polygon needs at least 3 distinct vertices")
    poly = Polygon(ring)
    if not poly.is_valid:
        raise ValueError(f"{name}: invalid polygon ({explain_validity(poly)})")
    if poly.area <= 0:
        raise ValueError(f"{name}: the polygon has no area")


class ExclusionZone(_Strict):
    """An area where a cold region is not potential seepage (the drainage channel, a pond),
    in local X/Y metres: regions there are reported ``excluded`` and raise no alarm.

    Attributes
    ----------
    name
        What a dam engineer calls it ("toe drain").
    polygon
        Vertices ``[[X, Y], …]``, at least three; closing the ring is optional.
    """

    name: str = Field(min_length=1)
    polygon: list[tuple[float, float]] = Field(min_length=3)

    @model_validator(mode="after")
    def _valid_polygon(self) -> Self:
        _check_polygon(f"exclusion zone '{self.name}'", self.polygon)
        return self


class DamRegions(_Strict):
    """The parts of the dam that comparisons report on, as plan polygons (local X/Y metres).

    Attributes
    ----------
    crest, upstream_slope, downstream_slope
        Vertices ``[[X, Y], …]``, at least three; ``None`` where not given. A point in
        none of them counts as ``surroundings``.
    """

    crest: list[tuple[float, float]] | None = Field(None, min_length=3)
    upstream_slope: list[tuple[float, float]] | None = Field(None, min_length=3)
    downstream_slope: list[tuple[float, float]] | None = Field(None, min_length=3)

    def polygons(self) -> dict[str, list[tuple[float, float]]]:
        """The regions given, by name."""
        return {k: v for k, v in self.model_dump().items() if v is not None}


class DamConfig(_Strict):
    """One dam: where it is, how its coordinates are defined, what is watched.

    Attributes
    ----------
    name
        Short identifier, used in table partitions: letters, digits, ``_ - .``.
    projection
        ``auto``, any CRS text pyproj reads, or :class:`TmercSpec` parameters.
    height_reference
        What local Z means (the dam's height datum), for reports.
    gcp_file
        GCP coordinates in the local system, relative to the config file.
    fence_zones
        The electronic fence.
    footprint
        The dam body in plan (toe to toe, abutment to abutment), ``[[X, Y], …]`` local
        metres; a cold region outside it is reported ``outside`` and raises no alarm.
        ``None``: every region counts as on the dam.
    exclusion_zones
        Areas where cold is not seepage (:class:`ExclusionZone`).
    schedule
        Cron expression (five fields) of routine inspection flights, or ``None``.
    data
        The dam's data folder (:class:`damwatch.dataset.DamData` layout: ``epochs/<id>/``
        with each flight), relative to the config file; ``None``: the config's own folder.
    regions
        Crest and slopes for per-region statistics of a comparison (:class:`DamRegions`).
    """

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")
    projection: str | TmercSpec = "auto"
    height_reference: str = "local dam datum"
    gcp_file: Path | None = None
    fence_zones: list[FenceZone] = Field(default_factory=list)
    footprint: list[tuple[float, float]] | None = Field(None, min_length=3)
    exclusion_zones: list[ExclusionZone] = Field(default_factory=list)
    regions: DamRegions = DamRegions()
    schedule: str | None = None
    data: Path | None = None

    @field_validator("footprint")
    @classmethod
    def _footprint(cls, v: list[tuple[float, float]] | None) -> list[tuple[float, float]] | None:
        if v is not None:
            _check_polygon("footprint", v)
        return v

    @field_validator("schedule")
    @classmethod
    def _cron(cls, v: str | None) -> str | None:
        if v is not None and len(v.split()) != 5:
            raise ValueError(f"'{v}' is not a five-field cron expression (minute hour day month weekday)")
        return v

    def footprint_polygon(self) -> list[tuple[float, float]] | None:
        """The dam's plan outline for a comparison's crop: ``footprint``, else the outline of
        the fence zones' union (its convex hull where the zones do not touch), else ``None``."""
        if self.footprint is not None:
            return list(self.footprint)
        if not self.fence_zones:
            return None
        from shapely import Polygon, unary_union

        union = unary_union([Polygon(z.polygon) for z in self.fence_zones])
        outline = union if isinstance(union, Polygon) else union.convex_hull
        return [(float(x), float(y)) for x, y in list(outline.exterior.coords)[:-1]]

    @property
    def projection_spec(self) -> str | dict[str, Any]:
        """The projection in the form :meth:`damwatch.projection.Projection.from_spec` takes."""
        if isinstance(self.projection, TmercSpec):
            return self.projection.model_dump()
        return self.projection


def load_dam_config(path: str | Path) -> DamConfig:
    """Read and validate ``dam.yaml``; resolve ``gcp_file`` inside the config's folder and
    ``data`` against it (so that ``cfg.data`` is always a folder).

    Raises
    ------
    ConfigError
        Naming the file and key of every unknown key or bad value, a ``gcp_file`` that
        leads outside the config's folder, or a relative ``data`` that does (``../..``).
    """
    path = Path(path)
    data = read_yaml(path)
    try:
        cfg = DamConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, str(path))) from None
    root = path.parent.resolve()
    if cfg.gcp_file is not None:
        resolved = (root / cfg.gcp_file).resolve()
        if not resolved.is_relative_to(root):
            raise ConfigError(
                f"{path}: gcp_file '{cfg.gcp_file}' leads outside the config's folder {root}; "
                "keep the GCP file beside dam.yaml or below it"
            )
        cfg = cfg.model_copy(update={"gcp_file": resolved})
    flights = (root / (cfg.data or ".")).resolve()
    if cfg.data is not None and not cfg.data.is_absolute() and not flights.is_relative_to(root):
        raise ConfigError(
            f"{path}: data '{cfg.data}' leads outside the config's folder {root}; give the flights' "
            "folder as an absolute path (the operator's explicit choice) or one below dam.yaml"
        )
    return cfg.model_copy(update={"data": flights})
