"""Stage ``transform``: the geodetic → local-dam transformation (paper Eq. 1, 3, 10, 11)."""

from damwatch.transform.fit import (
    FitResult,
    TransformPrecision,
    fit_transform,
    gcp_only_params,
    minimum_pairs,
)
from damwatch.transform.models import (
    AnomalySurface,
    Helmert7Transform,
    PlaneAnomalyTransform,
    Transform,
    transform_from_dict,
)
from damwatch.transform.pairs import ControlPairs, read_pairs_csv, write_pairs_csv
from damwatch.transform.report import ResidualReport

__all__ = [
    "AnomalySurface",
    "ControlPairs",
    "FitResult",
    "Helmert7Transform",
    "PlaneAnomalyTransform",
    "ResidualReport",
    "Transform",
    "TransformPrecision",
    "fit_transform",
    "gcp_only_params",
    "minimum_pairs",
    "read_pairs_csv",
    "transform_from_dict",
    "write_pairs_csv",
]
