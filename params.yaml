# Every knob of damwatch, one section per stage. Unknown keys are errors.

synth:                      # the digital twin
  seed: 1                   # same seed -> byte-identical output
  dam: case1                # case1 (13 m high, 75 m crest) | case2 (21.12 m, 108 m)
  profile: tiny             # tiny | small | full
  image_width: null         # RGB width, px; null: the profile's (800, 1600, 4056)
  epochs: 1
  site:                     # where the dam lies and the true WGS-84 <-> local relation
    lat_deg: 29.6
    lon_deg: 106.5          # CGCS2000 zone CM 105E (EPSG:4544)
    theta_deg: 32.0         # local axes from the Gauss-Kruger grid, counter-clockwise
    mx_ppm: -230.0          # metric local frame: the map scale (-260 ppm here) +- 30 ppm of datum anisotropy
    my_ppm: -290.0
    anomaly_m: 28.4         # zeta = Z - h at the crest origin
    anomaly_tilt_ppm: [30.0, -45.0]                    # mm/km: a geoid slope of ~10 arc-seconds
    anomaly_curvature_per_km2_m: [0.01, -0.015, 0.02]  # xy, x^2, y^2
    anomaly_wave_amplitude_m: 0.012                    # non-polynomial part
    anomaly_wave_length_m: 700.0
  sensors:                  # DJI M300 RTK + H20T published specs; all sigmas 0 = exact
    gnss_horizontal_m: 0.01
    gnss_vertical_m: 0.015
    gnss_ppm: 1.0
    rtk_base_distance_m: 2000.0
    rtk_float_fraction: 0.0
    rtk_float_factor: 20.0
    gimbal_pitch_roll_deg: 0.02
    gimbal_yaw_deg: 0.1
    lrf_constant_m: 0.2     # laser: +-(0.2 m + 0.15 % D)
    lrf_relative: 0.0015
    lrf_bound_sigmas: 2.0
    total_station_horizontal_m: 0.002
    total_station_vertical_m: 0.003
    lever_arm_m: [0.10, 0.0, 0.35]   # camera from antenna, body frame x fwd, y right, z down
    gnss_mode: rtk          # rtk | plain (uncorrected GNSS: metre errors, no RTK tags, EXIF GPSDOP)
    plain_bias_horizontal_m: 1.5     # plain: slowly varying error (Gauss-Markov), per axis …
    plain_bias_vertical_m: 3.0
    plain_bias_time_s: 900.0         # … its correlation time
    plain_noise_horizontal_m: 0.3    # plain: white error, fix to fix
    plain_noise_vertical_m: 0.6
    plain_pdop: 1.6                  # plain: written as EXIF GPSDOP (null: none, as DJI writes)
  gcps:
    count: 14
    marker_size_m: null     # null: the profile's size (tiny 2.0 m, small 1.2 m, full 0.8 m)
  people:
    count: 8                # pedestrians per epoch
    distractors: 6          # posts, bushes, boulders
  seepage:
    delta_k: -4.0           # seepage patch: cooler by 4 K at its centre
    area_m2: 12.0
    growth_per_epoch: 1.3
    appear_epoch: 1         # S02 appears from this epoch, S03 vanishes from vanish_epoch
    vanish_epoch: 1
    varied: 3               # S04 … in every epoch, of varied size and depth:
    varied_area_m2: [2.0, 30.0]
    varied_delta_k: [-5.0, -1.5]
    cool_spots: 2           # cool areas outside the dam: not seepage
    damp_hollows: 2         # damp hollows off the dam, 1.5-3 K cooler: not seepage
    wet_soil: 2             # broad wet soil on the face, 0.3-0.8 K cooler: not seepage
    hours: [14.0, 11.0, 15.5]  # time of day of each epoch's flight (cycled)
    texture_k: 0.6          # temperature texture within grass and soil
    shadow_lag: 0.35        # share of the sun's loading a cast shadow keeps (thermal lag)
    vignetting_k: 0.5       # radiometric fall-off at the image corners
    drift_k: 0.3            # slow offset drift from frame to frame
    netd_k: 0.05            # sensor noise (H20T NETD <= 50 mK)
  pairs:                    # `damwatch synth --mode pairs`
    n_pairs: 14             # control pairs
    n_check: 200            # exact check points
    noise_planar_m: 0.01    # std of local X, Y of the control pairs
    noise_vertical_m: 0.015 # std of local Z
  settlement:               # the crest settles by a known amount (damwatch compare --epochs finds it)
    epoch: null             # first settled epoch (0-based); null: none
    amount_m: 0.10          # down, at the crest
    x_from_m: -15.0         # fully settled stretch of the crest, local X
    x_to_m: 15.0
    taper_m: 5.0            # linear taper beyond its ends and down the slopes

ingest:
  lever_arm_m: [0.10, 0.0, 0.35]   # camera from the RTK antenna, body frame x fwd, y right, z down
  require_rtk_fixed: true          # RTK float/single images become check pairs

sfm:                        # pycolmap, CPU
  matcher: auto             # auto | exhaustive | spatial (pairs from the GNSS positions)
  exhaustive_max_images: 60
  max_num_features: 8000
  spatial_max_neighbors: 30
  spatial_max_distance_m: 250.0
  use_pose_priors: true     # GNSS positions as priors of the mapper
  prior_position_std_m: [0.05, 0.10]   # horizontal, vertical (images without RTK σ tags)
  prior_std_from_rtk: true  # each prior weighted by the image's RtkStdLon/Lat/Hgt …
  prior_std_floor_m: [0.005, 0.008]    # … but never tighter than this
  prior_position_std_plain_gps_m: [2.0, 5.0]  # no RTK, no EXIF accuracy tag (GPS SPS PS 2008: 3 m / 5 m
                                              # at 95 % for good receivers, 9 m / 15 m the bound)
  prior_gps_uere_m: 4.0     # EXIF GPSDOP x this = the sigma (single-frequency code range error, 1 sigma)
  prior_check_alpha: 0.01   # warn when more centres lie outside their prior's 95 % ellipsoid than chance allows
  refine_focal: true
  refine_principal_point: false
  refine_distortion: true   # in the final adjustment (held at the guess while mapping)
  num_threads: 2
  random_seed: 0
  min_registered_fraction: 0.5
  registration:             # GCPs: observations, triangulation, similarity to the local system
    observations: detect    # detect (ArUco targets) | odm (gcp_list.txt) | metashape (markers.csv)
    odm_pixel_origin: pixel_center
    max_gcp_distance_m: 5000.0   # farther from the flight: wrong CRS or zone
    inlier_px: 4.0
    min_views: 2
    min_angle_deg: 2.0
    ransac_threshold_m: 0.25
    outlier_k: 3.5
    local_sigma_m: 0.005    # total-station sigma per axis
    leave_one_out: true
    seed: 0
    mode: auto              # similarity | levelled (the GNSS level kept) | auto: levelled for thin, crest-like GCPs
    level_sigma_arcsec: 20.0  # levelled: sigma of the GNSS level vs the plumb line (deflection); 0 = about Z only
    thin_ratio: 0.25
    scale: auto             # auto | gcps | gnss (keep the RTK-fixed scale; auto: gnss when levelled)

transform:
  model: four_param         # four_param | fixed_anomaly | helmert7
  height_order: 2           # altitude-anomaly order (four_param): 0, 1, 2
  equal_scales: false       # force mx = my
  helmert_frame: ecef       # helmert7 source: ecef | projected
  loss: soft_l1             # robust ranking pass: linear | huber | soft_l1
  f_scale_m: 0.05           # where the robust loss flattens
  outlier_k: 3.5            # k-sigma deleted-residual test (planar with the same false-alarm rate)
  min_sigma_m: 0.002        # floor of the residual scale
  leave_one_out: true
  select_height_order: false # true: the order ≤ height_order with the least leave-one-out vertical error
                            # (off: at the pairs' 15 mm noise it picks order 0, worse over the volume)
  max_condition: 1.0e+6     # above this the points cannot determine the model

localise:                   # targets from pose + laser range (σ: DJI M300 RTK + H20T spec)
  gnss_horizontal_m: 0.012  # antenna σ where the image has no RtkStd tags
  gnss_vertical_m: 0.017
  gimbal_yaw_deg: 0.1       # also the aircraft heading's σ
  gimbal_pitch_roll_deg: 0.02
  lrf_constant_m: 0.2       # laser bound ±(a + b·D) …
  lrf_relative: 0.0015
  lrf_bound_sigmas: 2.0     # … taken as this many σ
  pixel_sigma_px: 1.0       # σ of a box's bottom-centre pixel
  surface_cell_m: 0.5       # DEM cell of a surface made from a point cloud
  surface_fill_distance_m: 2.0
  near_nadir_deg: 10.0      # Eq. 13 applies within this of −90° pitch
  person_centre_height_m: 0.85  # centre above the feet, where a steep view cannot measure it
  confidence: 0.95          # of the error ellipses

fence:
  kinds: [person]           # what the fence watches
  dwell_radius_m: 2.0       # sightings closer than this are one place
  dwell_min_images: 3       # a place in this many images of one flight is a dwell …
  dwell_min_epochs: 2       # … or in this many flights
  hotspot_cell_m: 5.0

thermal:                    # seepage: the stated criterion (damwatch/thermal/criterion.py)
  background_window_m: 20.0 # robust background: median over windows this wide on the ground
  background_passes: 2      # recomputed leaving out the cold pixels found
  dt_min_k: 1.0             # cold: below the background by more than this, kelvin …
  k_sigma: 4.0              # … and by more than this many local robust sigma (1.4826 x MAD)
  sigma_floor_k: 0.05       # sigma never below the H20T's NETD
  min_area_m2: 1.0          # regions smaller on the ground are dropped
  ring_gap_m: 0.5           # enclosure: a ring this far outside the region …
  ring_width_m: 2.0         # … this wide, in 8 sectors …
  enclosure_sectors: 6      # … this many warmer than the region by dt_min_k
  fuse_overlap: 0.2         # one anomaly: dam-frame polygons overlapping by this share of the smaller
  alarm_min_views: 2        # an alarm is found in this many images; fewer: "unconfirmed"
  dji_sdk: null             # DJI R-JPEGs: your DJI Thermal SDK's libdirp.so (or its folder); null: $DAMWATCH_DJI_TSDK
  override_measurement: false  # false: each JPEG's own recorded values, the four below only where it has none
  emissivity: 0.95          # wet grass, soil
  reflected_c: 23.0         # reflected apparent temperature, C (DJI default)
  humidity_pct: 70.0        # relative humidity, % (DJI default)
  distance_m: 25.0          # to the surface, m (DJI SDK's H20T limit)
  plausible_c: [-60.0, 500.0]  # C: an image outside this (over 1 % of its pixels) is refused
  camera:                   # H20T thermal, 640x512 (damwatch.camera.h20t_thermal); scaled to smaller images
    width: 640
    height: 512
    fx: 1125.0              # 13.5 mm / 12 um
    fy: 1125.0
    cx: 320.0
    cy: 256.0
    k1: 0.0
    k2: 0.0
    p1: 0.0
    p2: 0.0
    lens_offset_m: [0.0, 0.0, 0.0]      # thermal lens from the wide lens, wide camera frame (x right, y down, z fwd)
    lens_rotation_deg: [0.0, 0.0, 0.0]  # wide -> thermal camera, rotation vector; 0: parallel (the twin)

compare:                    # cloud vs laser scan, epoch vs epoch (damwatch compare)
  max_frame_offset_m: 250.0 # centroids farther apart: not the same frame (an error)
  crop: true                # to dam.yaml's footprint (--no-crop: whole clouds) ...
  crop_margin_m: 5.0        # ... grown by this much (the surroundings)
  voxel_m: null             # thin while reading, one point per cube this size; null: all
  sor_k: 8                  # statistical outlier removal: k neighbours (0: off) ...
  sor_std_ratio: 3.0        # ... mean distance beyond mean + 3 sigma
  vegetation: height        # height (above a fitted ground) | colour (excess green) | none
  vegetation_max_height_m: 0.5
  vegetation_cell_m: 1.0
  ground_percentile: 10.0
  excess_green_min: 0.1
  normal_k: 12              # signed distance: the scan's local plane from 12 neighbours
  m3c2: true                # py4dgeo M3C2 in a cloud-to-scan comparison too
  core_spacing_m: 0.5       # M3C2 core points: one per 0.5 m cube of the compared cloud
  normal_radii_m: [0.5, 1.0, 2.0]  # multiscale normals
  cylinder_radius_m: 0.5
  max_distance_m: 1.0
  registration_error_m: 0.0 # added to the level of detection
  robust: true              # median / IQR in the cylinders
  min_points: 5             # fewer points of either cloud in a cylinder: no distance (no spread to judge it by)
  icp: false                # extra ICP-aligned comparison, reported separately
  icp_max_distance_m: 0.5
  histogram_limit_m: 0.5
  change_cell_m: 1.0        # epoch change: significant-change map cells ...
  change_min_area_m2: 5.0   # ... areas smaller than this not reported (chance pairs of cells)
  change_min_share: 0.5     # ... a cell counts when this share of its core points is significant

trend:                      # seepage across epochs (damwatch/trend/series.py)
  match_overlap: 0.2        # same place: outlines overlap by this share of the smaller …
  match_distance_m: 3.0     # … or centroids this close
  change_sigmas: 2.0        # growing/shrinking: area change beyond this many sigma …
  min_relative_change: 0.15 # … and beyond this share of the earlier area
  area_floor_rel: 0.05      # relative sigma of one epoch's area its views cannot show

detect:                     # pedestrian detector (issues 12, 24); the shipped model's CPU budget
  variant: yolov8           # yolov8 | yolov8-p2 | dam (ConvNeXt V2 + ODConv + P2 head); yolov8: the fastest on CPU
  scale: n                  # n | s
  box_loss: wiou3           # ciou | wiou3 (Wise-IoU v3)
  imgsz: 320                # training input side and inference tile, px, multiple of 32 (paper: 960 on a GPU)
  epochs: 20                # (paper: 200)
  batch: 16
  lr0: 0.01                 # SGD (paper: 0.01, weight decay 0.0005)
  lrf: 0.01                 # final lr = lr0 · lrf (linear decay)
  momentum: 0.937
  weight_decay: 0.0005
  warmup_epochs: 1.0
  warmup_bias_lr: 0.1
  warmup_momentum: 0.8
  ema_decay: 0.9999         # EMA of the weights, ramped with tau updates
  ema_tau: 2000.0
  box_gain: 7.5             # loss weights
  cls_gain: 0.5
  dfl_gain: 1.5
  wiou_momentum: null       # Wise-IoU running mean; null: 1 − 0.05^(1/steps), the paper's rule
  augment: true             # mosaic, scale/translate, flip, HSV (draws from seed, epoch, image)
  mosaic: 1.0               # probability of a 4-image mosaic
  fliplr: 0.5
  aug_scale: 0.5            # scale 1 ± this
  aug_translate: 0.1        # shift ± this · imgsz
  hsv_h: 0.015
  hsv_s: 0.7
  hsv_v: 0.4
  seed: 0
  data:                     # the twin's detector images (DVC stage detector_data): crops of flight captures
    images: 1600            # training images (K-fold splits them)
    seed: 2024
    val_images: 150         # scored after every epoch (the validation curve), another seed
    val_seed: 77
    test_images: 250        # held-out test set, from a seed no training or validation image uses
    test_seed: 9156
    dam: all                # case1 | case2 | all: the preset most images show
  kfold:
    k: 5                    # folds (paper: 5); a scene's images share a fold
    seed: 0
    epochs: 2               # each fold model's (null: detect.epochs); 2 cores cannot train 5 full models
  predict:                  # running the model on a flight
    weights: data/models/detector.safetensors   # relative: from here, else damwatch's folder
    conf_thres: 0.25
    iou_thres: 0.7
    max_det: 300
    sliced: true            # tiles of the model's input size over the full frame
    tile: null              # px; null: the model's imgsz
    overlap: 0.2
    full_frame: false       # also the whole frame letterboxed (large people)
    zone_tiles_only: true   # inspections: search only tiles that can show a fence zone (pose + surface)
    max_gsd_m: 0.06         # search only frames this fine at their centre, m/px (shoulders >= 8 px); null: all
    backend: torch          # or onnxruntime: exported once, checked against torch, faster on CPU

demo:                       # damwatch demo: the main job on the twin (synth's values)
  flights: 3                # flights a month apart: the trends and epoch comparison follow them
