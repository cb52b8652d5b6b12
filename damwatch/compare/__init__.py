"""Cloud-to-scan comparison and surface change between epochs (issue 14).

* :mod:`damwatch.compare.io` — :func:`~damwatch.compare.io.read_cloud` for PLY, PCD,
  XYZ/CSV, LAS and LAZ; the distance-coloured PLY with scalar fields for CloudCompare.
  The readers it dispatches to check every header against the file before allocating:
  :mod:`~damwatch.compare.ply`, :mod:`~damwatch.compare.pcd` (with
  :mod:`~damwatch.compare.lzf`), :mod:`~damwatch.compare.text` and
  :mod:`~damwatch.compare.las` (LAZ decoded in a child process).
* :mod:`damwatch.compare.prepare` — frame check, crop to the dam's footprint, statistical
  outlier removal, vegetation filter, regions.
* :mod:`damwatch.compare.distances` — unsigned C2C, signed along the scan's normal, M3C2
  (py4dgeo) with its level of detection.
* :mod:`damwatch.compare.stats` — mean, median, RMS, σ, p95, shares within 5/10/20 cm.
* :mod:`damwatch.compare.pipeline` — the comparison, the epoch change and its
  significant areas, the histogram and change map.
* :mod:`damwatch.compare.georef` — the SfM cloud registered by GNSS only, into the dam
  frame (the "before" of the paper's Fig. 18).

Nothing is imported here, so that :mod:`damwatch.localise.surface` can use the readers
without importing the rest.
"""
