"""Cloud-to-scan comparison and surface change between epochs (issue 14).

* :mod:`damwatch.compare.prepare` — frame check, crop to the dam's footprint, statistical
  outlier removal, vegetation filter, regions.
* :mod:`damwatch.compare.distances` — unsigned C2C, signed along the scan's normal, M3C2
  (py4dgeo) with its level of detection.
* :mod:`damwatch.compare.stats` — mean, median, RMS, σ, p95, shares within 5/10/20 cm.
* :mod:`damwatch.compare.pipeline` — the comparison, the epoch change and its
  significant areas, the histogram and change map.
* :mod:`damwatch.compare.georef` — the SfM cloud registered by GNSS only, into the dam
  frame (the "before" of the paper's Fig. 18).

The clouds are read and written by :mod:`damwatch.clouds`. Nothing is imported here.
"""
