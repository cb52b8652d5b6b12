"""Point clouds on disk: one reader for PLY, PCD, XYZ/CSV, LAS and LAZ, and the writers.

* :mod:`damwatch.clouds.io` — :func:`~damwatch.clouds.io.read_cloud` (and
  :func:`~damwatch.clouds.io.read_points`) for every format, :func:`~damwatch.clouds.io.write_cloud`
  (a coloured cloud) and :func:`~damwatch.clouds.io.write_scalar_ply` (per-point fields for
  CloudCompare).
* The readers it dispatches to check every header against the file before allocating:
  :mod:`~damwatch.clouds.ply`, :mod:`~damwatch.clouds.pcd` (with :mod:`~damwatch.clouds.lzf`),
  :mod:`~damwatch.clouds.text` and :mod:`~damwatch.clouds.las` (LAZ decoded in a child
  process, :mod:`~damwatch.clouds._laz_child`); :mod:`~damwatch.clouds.voxel` thins while
  reading.

The SfM stage writes its cloud here, the localise stage reads its surface model here and
the compare stage both: none of them imports another for it.
"""
