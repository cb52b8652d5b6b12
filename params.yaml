# Every knob of damwatch, one section per stage. Unknown keys are errors.
# Written by `damwatch params --write-defaults` from damwatch/params.py (the defaults and
# the meaning of each field); edit a value here, its meaning there.

synth:                      # the digital twin
  seed: 1                   # Seed of every random draw; the same seed gives byte-identical output.
  dam: case1                # Dam preset: case1 (height 13 m, crest 75 m) or case2 (21.12 m, 108 m).
  # tiny (a dozen or two ~800×600 images, for tests), small or full (hundreds of images at camera
  # resolution).
  profile: tiny
  # Width of the RGB images, pixels; null keeps the profile's (tiny 800, small 1600, full 4056).
  image_width: null
  epochs: 1                 # Number of inspection epochs of the same dam.
  site:                     # where the twin's dam lies and its true geodetic ↔ local relation
    # Crest origin, degrees (default near 29.6°N, 106.5°E: CGCS2000 zone CM 105°E).
    lat_deg: 29.6
    lon_deg: 106.5
    # Rotation of the local axes from the Gauss–Krüger grid, degrees (counter-clockwise).
    theta_deg: 32.0
    mx_ppm: -230.0          # Scale corrections along local X and Y, ppm.
    my_ppm: -290.0
    # Altitude anomaly ζ = Z − h at the crest origin, metres (Z local, h ellipsoidal).
    anomaly_m: 28.4
    anomaly_tilt_ppm: [30.0, -45.0]  # Linear slope of ζ along X and Y, mm per km (= ppm).
    # Quadratic terms of ζ, metres per km², for xy, x² and y².
    anomaly_curvature_per_km2_m: [0.01, -0.015, 0.02]
    # A smooth non-polynomial term (a sinusoid), so that no fitted order is exact.
    anomaly_wave_amplitude_m: 0.012
    anomaly_wave_length_m: 700.0
  sensors:                  # noise of the twin's sensors; every σ at 0 gives exact geometry
    # Constant part of the RTK position σ per horizontal axis and vertical, metres.
    gnss_horizontal_m: 0.01
    gnss_vertical_m: 0.015
    gnss_ppm: 1.0           # Distance-proportional part, ppm of rtk_base_distance_m.
    rtk_base_distance_m: 2000.0  # Distance to the RTK base or network reference, metres.
    # Fraction of images whose RTK solution is float (flag 34) with rtk_float_factor times the
    # noise; the rest are fixed (flag 50).
    rtk_float_fraction: 0.0
    rtk_float_factor: 20.0  # Noise multiplier of float solutions.
    gimbal_pitch_roll_deg: 0.02  # σ of the recorded gimbal pitch/roll and yaw (heading), degrees.
    gimbal_yaw_deg: 0.1
    lrf_constant_m: 0.2     # The rangefinder's accuracy bound ±(constant + relative · D).
    lrf_relative: 0.0015
    # How many σ the bound is taken to be (2: the bound holds for ~95 % of shots).
    lrf_bound_sigmas: 2.0
    total_station_horizontal_m: 0.002  # σ of the GCPs' surveyed local coordinates, metres.
    total_station_vertical_m: 0.003
    # Camera centre relative to the RTK antenna reference, in the aircraft body frame (x forward, y
    # right, z down), metres; the metadata carry the antenna position.
    lever_arm_m: [0.1, 0.0, 0.35]
    # rtk (the M300 RTK: the gnss_*/rtk_* noise, RtkFlag and RtkStd tags) or plain: the aircraft's
    # own uncorrected GNSS, metre-level, the JPEGs without any RTK tag (GpsStatus="Normal") but with
    # EXIF GPSDOP/GPSMeasureMode.
    gnss_mode: rtk
    # plain: σ per horizontal axis and vertical, metres, and correlation time, seconds, of the
    # slowly varying part of the error (a first-order Gauss–Markov process: satellite orbit and
    # clock, ionosphere and troposphere residuals of a single-frequency code solution change over
    # tens of minutes).
    plain_bias_horizontal_m: 1.5
    plain_bias_vertical_m: 3.0
    plain_bias_time_s: 900.0
    # plain: σ of the white part, metres, independent from fix to fix (code noise, multipath, the
    # shutter-to-fix timing of a moving aircraft).
    plain_noise_horizontal_m: 0.3
    plain_noise_vertical_m: 0.6
    # plain: the PDOP written as EXIF GPSDOP (3-D fix); null writes none, as DJI cameras do.
    plain_pdop: 1.6
  gcps:                     # the crest ground control points
    count: 14               # Number of crest targets (the paper: 14).
    # Side of the printed coded (ArUco) marker, metres, without its white margin; null for the
    # profile's size, large enough to be found in its images (tiny 2.0 m, small 1.2 m, full 0.8 m).
    marker_size_m: null
  people:                   # pedestrians and look-alike distractors in each epoch
    # People per epoch, spread over the crest, both slopes, the toe and the shore.
    count: 8
    distractors: 6          # Posts, bushes and boulders of a person's size per epoch.
  # cold (seeping) patches on the downstream face, cool ground that is not seepage, and the summer
  # background the thermal twin draws them on
  seepage:
    # Temperature difference of a seepage patch at its centre, kelvin (negative).
    delta_k: -4.0
    area_m2: 12.0           # Plan area of a seepage patch in the first epoch it appears, m².
    growth_per_epoch: 1.3   # Area factor from one epoch to the next of the growing patch (S01).
    appear_epoch: 1         # Epoch index (0, 1, …) from which the appearing patch S02 is there.
    vanish_epoch: 1         # Epoch index from which the vanishing patch S03 is gone.
    # Further seepage patches (S04 …) in every epoch, of areas drawn log-uniformly in varied_area_m2
    # and ΔT uniformly in varied_delta_k.
    varied: 3
    varied_area_m2: [2.0, 30.0]  # Their ranges, m² and kelvin.
    varied_delta_k: [-5.0, -1.5]
    cool_spots: 2           # Cool areas outside the dam (shaded wet ground) that are not seepage.
    # Damp hollows off the dam (beyond the toe, on the banks): cool, 1.5–3 K, not seepage.
    damp_hollows: 2
    # Broad wet soil on the downstream face, 0.3–0.8 K cooler with a 3 m soft edge: cool, not
    # seepage.
    wet_soil: 2
    # Local time of day of each epoch's flight, hours (cycled): solar loading follows it.
    hours: [14.0, 11.0, 15.5]
    texture_k: 0.6          # Amplitude of the temperature texture within grass and soil, kelvin.
    # Share of the solar loading that a cast shadow keeps (ground cools slowly: thermal lag).
    shadow_lag: 0.35
    vignetting_k: 0.5       # Radiometric fall-off at the image corners, kelvin (radial, squared).
    drift_k: 0.3            # Amplitude of the slow offset drift from frame to frame, kelvin.
    netd_k: 0.05            # Sensor noise σ, kelvin (the H20T: ≤ 0.05 K).
  pairs:                    # control pairs drawn from a known transform (synth --mode pairs)
    n_pairs: 14             # Number of control pairs (the paper: 14 crest GCPs).
    n_check: 200            # Number of independent, exact check points.
    noise_planar_m: 0.01    # Standard deviation of the noise added to local coordinates, metres.
    noise_vertical_m: 0.015
  settlement:               # the crest settles by a known amount from one epoch on
    epoch: null             # First epoch that has settled; null: no settlement.
    amount_m: 0.1           # Settlement at the crest, metres (positive: down).
    x_from_m: -15.0         # Stretch of the crest that settles fully, local X, metres.
    x_to_m: 15.0
    taper_m: 5.0            # Width of the linear taper around it, metres.

ingest:                     # how the images' metadata are read into camera positions
  # Camera centre relative to the RTK antenna reference in the aircraft body frame (x forward, y
  # right, z down), metres.
  lever_arm_m: [0.1, 0.0, 0.35]
  # Images whose RTK solution is not *fixed* become check pairs, not control pairs.
  require_rtk_fixed: true

sfm:                        # reconstructing a flight with pycolmap (CPU)
  # exhaustive, spatial (pairs chosen from the GNSS positions) or auto (exhaustive up to
  # exhaustive_max_images, spatial above).
  matcher: auto
  exhaustive_max_images: 60  # Largest flight matched exhaustively under auto.
  max_num_features: 8000    # SIFT features kept per image.
  # Spatial matching: neighbours per image, and their largest distance, metres.
  spatial_max_neighbors: 30
  spatial_max_distance_m: 250.0
  # Use the GNSS positions: the free reconstruction is aligned to them by a robust similarity, then
  # adjusted once more with them as position priors.
  use_pose_priors: true
  # σ of those priors (east/north, up), metres, for RTK images without RTK σ tags (or for every RTK
  # image with prior_std_from_rtk: false).
  prior_position_std_m: [0.05, 0.1]
  # Weight each image's prior by its own RtkStdLon/Lat/Hgt (DJI's RTK σ), so that a fixed solution
  # holds the block's shape and a float one hardly counts.
  prior_std_from_rtk: true
  # Smallest prior σ (horizontal, vertical), metres: the RTK σ says nothing of the antenna-to-camera
  # timing and lever arm, and a zero σ would freeze the camera.
  prior_std_floor_m: [0.005, 0.008]
  # σ (per horizontal axis, vertical), metres, of an image positioned without RTK (no RTK flag or σ
  # tags, or a single-point/DGNSS/SBAS RtkFlag) that carries no EXIF GPSHPositioningError or GPSDOP:
  # an uncorrected consumer GNSS.
  prior_position_std_plain_gps_m: [2.0, 5.0]
  # User-equivalent range error, metres (1σ), that turns EXIF GPSDOP into a σ: σ = DOP · UERE split
  # over the axes in the proportions of prior_position_std_plain_gps_m.
  prior_gps_uere_m: 4.0
  # False-alarm rate of the prior check: it warns when more camera centres lie outside their prior's
  # 95 % ellipsoid than a binomial with p = 0.05 allows at this level.
  prior_check_alpha: 0.01
  refine_focal: true        # What bundle adjustment may change in the cameras.
  refine_principal_point: false
  refine_distortion: true
  # Threads for extraction and matching (mapping and the adjustments run on one thread: COLMAP's
  # multi-threaded mapper is not repeatable run to run).
  num_threads: 2
  random_seed: 0            # Seed of the mapper's random choices.
  min_registered_fraction: 0.5  # Fewer registered images than this fraction is an error.
  registration:             # GCP observations, their triangulation and the registration
    # Where the GCPs' image positions come from: detect (the coded ArUco targets, found
    # automatically), odm (the epoch's gcp_list.txt) or metashape (a markers.csv of marker
    # projections).
    observations: detect
    # pixel_center (ODM/OpenSfM: the origin at the centre of the top-left pixel) or corner.
    odm_pixel_origin: pixel_center
    # GCPs farther than this from the flight's GNSS positions mean a wrong CRS/zone.
    max_gcp_distance_m: 5000.0
    # Triangulation: reprojection error of an agreeing observation, fewest views, and the smallest
    # largest angle between their rays.
    inlier_px: 4.0
    min_views: 2
    min_angle_deg: 2.0
    # Registration: RANSAC inlier distance, k-sigma outlier test, and σ of the GCPs' total-station
    # coordinates per axis.
    ransac_threshold_m: 0.25
    outlier_k: 3.5
    local_sigma_m: 0.005
    leave_one_out: true     # Score every control GCP by a registration without it.
    seed: 0                 # Seed of the RANSAC samples.
    # similarity (7 parameters), levelled (the model keeps the level of its GNSS priors, within
    # level_sigma_arcsec) or auto: levelled when the model is in the GNSS prior frame and the
    # control GCPs are thin (their plan spread across is below thin_ratio of the spread along), as
    # crest GCPs are.
    mode: auto
    # A levelled registration's σ of the GNSS level against the dam's vertical, arc seconds: the
    # deflection of the vertical (10–20″ in hilly ground) and the block's levelling.
    level_sigma_arcsec: 20.0
    thin_ratio: 0.25        # See mode.
    # gcps (the similarity's scale from the GCPs), gnss (keep the model's scale, which the RTK
    # priors fix to a few ppm; crest GCPs along 60–100 m fix it to ~100 ppm only) or auto: gnss
    # where the registration is levelled.
    scale: auto

transform:                  # fitting the geodetic → local transformation
  model: four_param         # four_param (Eq. 10 + 11), fixed_anomaly (Eq. 3) or helmert7 (Eq. 1).
  height_order: 2           # Order of the altitude-anomaly surface for four_param: 0, 1 or 2.
  equal_scales: false       # Force mx = my (a conformal plane similarity).
  helmert_frame: ecef       # Source frame of helmert7: ecef or projected (E, N, h).
  loss: soft_l1             # Robust loss of the first pass: linear, huber or soft_l1.
  f_scale_m: 0.05           # Residual size, metres, where the robust loss starts to flatten.
  # A control pair is an outlier when its residual, predicted by a fit without it and divided by its
  # standard deviation, fails a outlier_k-sigma test (vertical; planar with the same false-alarm
  # rate).
  outlier_k: 3.5
  # Floor of the robust residual scale, metres, so that exact data flag nothing.
  min_sigma_m: 0.002
  leave_one_out: true       # Also refit without each control pair and score it (a sharper check).
  # Choose the anomaly order (four_param), at most height_order, by its leave-one-out vertical
  # error: the lowest order within 2 % of the best, so that a quadratic is kept only where the pairs
  # show curvature (not noise).
  select_height_order: false
  # Condition numbers above this mean the points cannot determine the model.
  max_condition: 1000000.0

localise:                   # locating targets from a capture's pose and laser range
  # σ of the RTK antenna position, metres, where an image has no (or a zero) RtkStdLon/Lat/Hgt.
  gnss_horizontal_m: 0.012
  gnss_vertical_m: 0.017
  # σ of the gimbal angles (and of the aircraft heading, which turns the lever arm), degrees.
  gimbal_yaw_deg: 0.1
  gimbal_pitch_roll_deg: 0.02
  # The laser rangefinder's accuracy bound ±(a + b·D), taken as lrf_bound_sigmas σ.
  lrf_constant_m: 0.2
  lrf_relative: 0.0015
  lrf_bound_sigmas: 2.0
  pixel_sigma_px: 1.0       # σ of a box's bottom-centre (or centre) pixel, pixels.
  # Grid cell of the surface model (DEM) made from a point cloud, and how far holes are filled from
  # their neighbours, metres.
  surface_cell_m: 0.5
  surface_fill_distance_m: 2.0
  # A capture counts as near-nadir (Eq. 13 applies) when its pitch is within this of −90°.
  near_nadir_deg: 10.0
  # Height of a standing person's centre above the feet, metres: the centre point where a near-
  # vertical view cannot measure it.
  person_centre_height_m: 0.85
  confidence: 0.95          # Probability content of the reported error ellipses.

fence:                      # alerts, dwell records and hotspots of the electronic fence
  kinds: [person]           # Target kinds the fence watches.
  # Sightings within this distance (plan) of each other are the same place.
  dwell_radius_m: 2.0
  # A place seen in at least this many images of one flight is a dwell record …
  dwell_min_images: 3
  dwell_min_epochs: 2       # … and so is a place seen in at least this many flights.
  hotspot_cell_m: 5.0       # Cell size of the hotspot map, metres.

thermal:                    # reading thermal images and the stated seepage criterion
  background_window_m: 20.0  # Side of the background's median windows on the ground, metres.
  # Times the background is computed, each leaving out the previous pass's cold pixels.
  background_passes: 2
  dt_min_k: 1.0             # Least temperature deficit below the background, kelvin.
  k_sigma: 4.0              # Least deficit in local robust σ (1.4826 × MAD).
  sigma_floor_k: 0.05       # Smallest local σ, kelvin (the H20T's NETD is ≤ 0.05 K).
  min_area_m2: 1.0          # Smallest region on the ground, m².
  # The ring around a region for the enclosure test: from this far outside it, this wide, metres.
  ring_gap_m: 0.5
  ring_width_m: 2.0
  # Sectors (of 8) of the ring that must be warmer than the region by dt_min_k.
  enclosure_sectors: 6
  # Two regions of one flight are one anomaly when their dam-frame polygons overlap by at least this
  # share of the smaller one's area.
  fuse_overlap: 0.2
  # An anomaly on the dam is an alarm only when this many thermal images found it; with fewer it is
  # unconfirmed (one frame's glint, a wet patch's edge or a misregistration cannot fake a second
  # view).
  alarm_min_views: 2
  # The user's own DJI Thermal SDK (libdirp.so, or the folder holding it), needed for DJI R-JPEGs
  # only; null falls back to the environment variable DAMWATCH_DJI_TSDK.
  dji_sdk: null
  # false: a radiometric JPEG is converted with the measurement values its camera recorded, and the
  # four below fill in only what a file lacks; true: the four below replace the file's own (FLIR and
  # DJI R-JPEG; a TIFF's temperatures are final).
  override_measurement: false
  emissivity: 0.95          # Emissivity of the surface (wet grass and soil ≈ 0.95), 0.1–1.
  reflected_c: 23.0         # Reflected apparent temperature, °C (DJI's default 23 °C).
  humidity_pct: 70.0        # Relative humidity of the air, percent (DJI's default 70 %).
  # Distance to the surface, metres (DJI's SDK accepts 1–25 m for the H20T).
  distance_m: 25.0
  # The physical range of a surface temperature, °C (low, high): an image whose pixels lie outside
  # it (more than 1 % of them) is refused as damaged or misread; fewer become no-data.
  plausible_c: [-60.0, 500.0]
  camera:                   # the thermal camera and its lens beside the wide camera
    width: 640              # Sensor size, pixels.
    height: 512
    # Focal lengths and principal point, pixels (corner convention, as damwatch.camera.Intrinsics;
    # the H20T's 13.5 mm over 12 µm pixels: 1125).
    fx: 1125.0
    fy: 1125.0
    cx: 320.0
    cy: 256.0
    # OpenCV radial-tangential distortion of normalised coordinates (dimensionless).
    k1: 0.0
    k2: 0.0
    p1: 0.0
    p2: 0.0
    # Thermal lens centre relative to the wide camera's, in the wide camera's frame (x right, y
    # down, z forward), metres.
    lens_offset_m: [0.0, 0.0, 0.0]
    # Rotation from the wide camera's frame to the thermal camera's, as a rotation vector (axis ×
    # angle) in the wide camera's frame, degrees; (0, 0, 0) for parallel axes (the twin).
    lens_rotation_deg: [0.0, 0.0, 0.0]

trend:                      # seepage anomalies followed across epochs (damwatch.trend.series)
  # An anomaly continues a track when their plan outlines overlap by at least this share of the
  # smaller one's area …
  match_overlap: 0.2
  match_distance_m: 3.0     # … or when their centroids are this close, metres.
  change_sigmas: 2.0        # Growing / shrinking: the area changed by more than this many σ …
  min_relative_change: 0.15  # … and by more than this share of the earlier area.
  # Relative σ of one epoch's area that its views cannot show (soft edge, pixel grid).
  area_floor_rel: 0.05

# a cloud against a laser scan, and one epoch against another (damwatch.compare)
compare:
  # Two clouds whose centroids lie farther apart than this, metres, are in different frames: an
  # error.
  max_frame_offset_m: 250.0
  # Keep only the points inside the dam's footprint (dam.yaml) grown by crop_margin_m; --no-crop
  # turns it off.
  crop: true
  # How far around the footprint points are kept (the surroundings), metres.
  crop_margin_m: 5.0
  # Thin each cloud to one point per cube of this side while reading, metres; null keeps every
  # point.
  voxel_m: null
  # Statistical outlier removal: the mean distance to the sor_k nearest neighbours beyond the
  # cloud's mean + sor_std_ratio σ; sor_k 0 turns it off.
  sor_k: 8
  sor_std_ratio: 3.0
  vegetation: height        # height (points above a fitted ground), colour (excess green) or none.
  # height: points more than this above the ground are vegetation, metres.
  vegetation_max_height_m: 0.5
  # height: the ground's DEM cell, metres, and the percentile of a cell's heights taken as ground
  # (low: under grass and shrubs).
  vegetation_cell_m: 1.0
  ground_percentile: 10.0
  # colour: points with (2G − R − B) / (R + G + B) above this are vegetation.
  excess_green_min: 0.1
  # Neighbours of the local plane that gives the scan's normal for the signed distance.
  normal_k: 12
  # Compute M3C2 (py4dgeo) in a cloud-to-scan comparison (always in an epoch change).
  m3c2: true
  # M3C2 core points: the compared cloud thinned to one per cube of this side, metres.
  core_spacing_m: 0.5
  # M3C2 normal radii, metres; several: py4dgeo picks the most planar scale per core point.
  normal_radii_m: [0.5, 1.0, 2.0]
  cylinder_radius_m: 0.5    # M3C2 projection cylinder: radius and half-length, metres.
  max_distance_m: 1.0
  # Registration error added to M3C2's level of detection, metres (cloud to scan: 0; epoch to epoch:
  # the two epochs' registration uncertainty).
  registration_error_m: 0.0
  robust: true              # M3C2 with median and inter-quartile spread instead of mean and σ.
  # M3C2: core points with fewer points of either cloud in the cylinder get no distance.
  min_points: 5
  # Also align the cloud to the scan by ICP and report the comparison after it separately (the
  # comparison judges the transformation, so off by default).
  icp: false
  icp_max_distance_m: 0.5   # ICP correspondence distance, metres.
  histogram_limit_m: 0.5    # Histograms and the PLY's colours run from −limit to +limit, metres.
  change_cell_m: 1.0        # Epoch change: cells of the significant-change map, metres.
  # Epoch change: significant areas smaller than this are not reported, m².
  change_min_area_m2: 5.0
  # Epoch change: a cell is significant when this share of its core points is.
  change_min_share: 0.5

detect:                     # the pedestrian detector (issue 12): model and training
  # yolov8, yolov8-p2 (an extra stride-4 head) or dam (the paper's: ConvNeXt V2 + ODConv + P2).
  variant: yolov8
  scale: n                  # n or s (Ultralytics' depth/width multiples).
  box_loss: wiou3           # ciou or wiou3 (Wise-IoU v3, the paper's).
  imgsz: 320                # Training input side, pixels, a multiple of 32 (the paper: 960).
  # Training length and images per step (the paper: 200 epochs at 960 px on a GPU).
  epochs: 32
  # A schedule lengthened after it ran: a finished run of this many epochs (its rate decayed over
  # them to lr0 · lrf) trains on to epochs, the rate restarting where a schedule of epochs is at
  # that epoch (a warm restart; its checkpoint is kept, so a lengthened model trains only the new
  # epochs).
  extended_from_epochs: 20
  batch: 16
  # SGD learning rate, and the share of it reached at the last epoch (linear decay: the last epoch's
  # rate is lr0 · lrf; the paper: lr0 0.01, weight decay 0.0005).
  lr0: 0.01
  lrf: 0.01
  # SGD's (weight decay on conv/linear weights only, not on biases or norms).
  momentum: 0.937
  weight_decay: 0.0005
  # Epochs (may be fractional) of linear warm-up from warmup_bias_lr (biases), 0 (other weights) and
  # warmup_momentum.
  warmup_epochs: 1.0
  warmup_bias_lr: 0.1       # Where the warm-up starts.
  warmup_momentum: 0.8
  # Exponential moving average of the weights: decay ema_decay · (1 − exp(−u/τ)) after u updates.
  ema_decay: 0.9999
  ema_tau: 2000.0
  box_gain: 7.5             # Loss weights λ.
  cls_gain: 0.5
  dfl_gain: 1.5
  # Of Wise-IoU's running mean of the IoU loss; null: the paper's rule 1 − 0.05^(1/(epochs · batches
  # per epoch)), so that the start value keeps a weight of 5 % at the end of the run.
  wiou_momentum: null
  # Augment the training images (damwatch.detect.augment); the draws of image i in epoch e come from
  # (seed, e, i).
  augment: true
  mosaic: 1.0               # Probabilities of a four-image mosaic and of a left–right flip.
  fliplr: 0.5
  aug_scale: 0.5            # Random scale 1 ± aug_scale and shift ± aug_translate · imgsz.
  aug_translate: 0.1
  hsv_h: 0.015              # Gains of the hue, saturation and value jitter.
  hsv_s: 0.7
  hsv_v: 0.4
  seed: 0                   # Of the weight initialisation and the batch order.
  data:                     # the twin's detector dataset (DVC stage detector_data)
    images: 1600            # Training images (K-fold splits them) and the seed they are drawn from.
    seed: 2024
    # Images scored after every training epoch (the validation curve), from a seed of their own;
    # they choose nothing (the last epoch's weights are kept).
    val_images: 150
    val_seed: 77
    # The held-out test set, from a seed no training or validation image uses.
    test_images: 250
    test_seed: 9156
    dam: all                # The preset most images show (case1, case2 or all).
  kfold:                    # K-fold cross-validation (the paper: k = 5)
    k: 5                    # Folds (the paper: 5); images of one source scene always share a fold.
    seed: 0                 # Of the order in which equal-sized scenes are dealt to folds.
    # Each fold model's epochs, in one schedule; the folds use nothing of the shipped model's length
    # (detect.epochs, detect.extended_from_epochs).
    epochs: 2
  predict:                  # running the detector on a flight's images
    # The model: a .safetensors file with its JSON sidecar; a relative path is looked up from the
    # working folder, then from damwatch's own folder (the shipped
    # data/models/detector.safetensors).
    weights: data/models/detector.safetensors
    conf_thres: 0.25        # Score threshold, NMS IoU and the most detections, per tile (or image).
    iou_thres: 0.7
    max_det: 300
    # Score a detection needs to be reported, after the tiles are merged: the shipped model's
    # operating point, its score of best F1 on the held-out validation set (0.375, damwatch detect
    # evaluate --data data/detector/val); a model trained anew should have its own chosen the same
    # way.
    min_score: 0.37
    # Cut full frames into overlapping tiles of tile px (tiny people stay as many pixels as the
    # model was trained on); false: the whole image letterboxed to the model's input size.
    sliced: true
    tile: null              # Tile side, px; null: the model's input size.
    overlap: 0.2            # Share of a tile that overlaps its neighbour.
    # Add a pass over the whole letterboxed frame to the tiles (large people).
    full_frame: false
    # In an inspection (where the capture's pose and a surface model are known), search only the
    # tiles that can show someone in a fence zone (damwatch.detect.zones); false: every tile.
    zone_tiles_only: true
    # In the detect flow, search only frames whose ground sampling distance at the centre
    # (damwatch.detect.gsd.frame_gsd_m) is at most this, metres a pixel (0.06: a person's half-metre
    # shoulders at least 8 px); coarser ones are counted and named, not searched; null: every frame.
    max_gsd_m: 0.06
    # torch, or onnxruntime: the weights exported to ONNX once (checked against torch by
    # damwatch.detect.export.export_onnx, kept in the user's cache folder by the weights' hash) and
    # run by ONNX Runtime, faster on a CPU; tiles at the model's input size only.
    backend: torch

demo:                       # damwatch demo: the main job, run on the digital twin
  # Flights (epochs) of the demo's twin, a month apart, so that the seepage trend and the epoch-to-
  # epoch comparison have something to follow; the twin is otherwise synth's (whose epochs is what
  # damwatch synth writes).
  flights: 3
