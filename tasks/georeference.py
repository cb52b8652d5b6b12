"""Stage ``georeference`` as a Prefect task: register a reconstruction to the GCPs, build the pairs.

Not cached and not persisted (``persist_result=False``): it takes seconds, and its result
(the model in the dam frame, the registration and the control pairs) stays in memory for
the flow to save.
"""

from __future__ import annotations

from pathlib import Path

from prefect import task

from damwatch.ingest.cameras import CameraTable
from damwatch.params import IngestParams, SfmParams
from damwatch.projection import Projection
from damwatch.sfm.gcps import GcpObservation, GroundControl
from damwatch.sfm.georef import Georeference, georeference
from damwatch.sfm.reconstruct import load_model
from tasks.retry import RETRY_TRANSIENT

__all__ = ["georeference_task"]


@task(**RETRY_TRANSIENT, name="georeference", persist_result=False)
def georeference_task(
    workdir: Path,
    table: CameraTable,
    projection: Projection,
    control: list[GroundControl],
    observations: list[GcpObservation],
    ingest: IngestParams,
    sfm: SfmParams,
) -> Georeference:
    """Check the cameras against their priors, register the reconstruction to the GCPs and
    build the control pairs."""
    return georeference(
        load_model(workdir),
        table,
        projection,
        control,
        observations,
        ingest=ingest,
        sfm=sfm,
    )
