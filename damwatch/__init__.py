"""damwatch: UAV photogrammetry and anomaly detection for small reservoir dams.

The core library: computation on arrays, dataclasses and typed parameters. It imports no
Prefect and no DVC. Two modules touch the outside world on purpose:
:mod:`damwatch.params` reads and validates ``params.yaml``, and :mod:`damwatch.dataset`
is the one module that knows the folder layout of a dam, an epoch and a run.
"""

__version__ = "0.1.0"
