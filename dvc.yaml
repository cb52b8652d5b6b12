# What `dvc repro` runs: the twin's control pairs and the transformation fitted from them
# (a Prefect flow); the twin's detector images, the K-fold cross-validation, the model to
# use and its scores on a held-out test set. Every stage runs a damwatch command and
# params.yaml feeds both; `dvc repro` re-runs the stages whose inputs, params or code
# changed. A stage's code is what its computation may import (the rule of the task caches,
# tasks.caching.import_closure; tests/test_dvc_pipeline.py checks each list against it):
# its own packages as folders, the few core modules beyond them as files; not the
# orchestration in cli/, flows/ and tasks/, nor damwatch/params.py (its values are the
# params). The detector's data, folds, weights and scores are small and kept in git
# (cache: false), so a fresh clone has the shipped model and `dvc status` can check it.
stages:
  synth:
    cmd: damwatch synth --mode pairs --out data/raw/demo
    deps:
      - damwatch/synth
      - damwatch/transform
      - damwatch/__init__.py
      - damwatch/adjustment.py
      - damwatch/atomic.py
      - damwatch/control_points.py
      - damwatch/csvtext.py
      - damwatch/dataset.py
      - damwatch/errors.py
      - damwatch/projection.py
      - damwatch/robust.py
    params:
      - synth
    outs:
      - data/raw/demo
  transform:
    cmd: damwatch flow fit-transform --dam data/raw/demo/dam.yaml --pairs data/raw/demo/pairs.csv
      --out data/interim/transform.json --tables data/tables --epoch demo
    deps:
      - data/raw/demo/pairs.csv
      - data/raw/demo/dam.yaml
      - damwatch/transform
      - damwatch/__init__.py
      - damwatch/adjustment.py
      - damwatch/atomic.py
      - damwatch/control_points.py
      - damwatch/csvtext.py
      - damwatch/damconfig.py
      - damwatch/errors.py
      - damwatch/projection.py
      - damwatch/robust.py
      - damwatch/store.py
    params:
      - transform
    outs:
      - data/interim/transform.json
  detector_data:
    cmd: damwatch detect data --out data/detector
    deps:
      - damwatch/synth
      - damwatch/transform
      - damwatch/__init__.py
      - damwatch/adjustment.py
      - damwatch/atomic.py
      - damwatch/control_points.py
      - damwatch/csvtext.py
      - damwatch/camera.py
      - damwatch/dataset.py
      - damwatch/errors.py
      - damwatch/ingest/__init__.py
      - damwatch/ingest/dji.py
      - damwatch/progress.py
      - damwatch/projection.py
      - damwatch/robust.py
    params:
      - detect.data
      - detect.imgsz
    outs:
      - data/detector:
          cache: false
  kfold:
    cmd: damwatch detect kfold --data data/detector/train --out data/models
    deps:
      - data/detector/train
      - damwatch/detect
      - damwatch/__init__.py
      - damwatch/atomic.py
      - damwatch/dataset.py
      - damwatch/errors.py
      - damwatch/localise/__init__.py
      - damwatch/localise/detections.py
      - damwatch/plots.py
      - damwatch/progress.py
      - damwatch/store.py
    params:
      - detect.kfold
      - detect.predict.iou_thres  # the folds' overlap suppression, as the pipeline's
      - params.yaml: &training  # what decides the weights (DetectParams.TRAINING_FIELDS) but its length
          - detect.variant
          - detect.scale
          - detect.box_loss
          - detect.imgsz
          - detect.batch
          - detect.lr0
          - detect.lrf
          - detect.momentum
          - detect.weight_decay
          - detect.warmup_epochs
          - detect.warmup_bias_lr
          - detect.warmup_momentum
          - detect.ema_decay
          - detect.ema_tau
          - detect.box_gain
          - detect.cls_gain
          - detect.dfl_gain
          - detect.wiou_momentum
          - detect.augment
          - detect.mosaic
          - detect.fliplr
          - detect.aug_scale
          - detect.aug_translate
          - detect.hsv_h
          - detect.hsv_s
          - detect.hsv_v
          - detect.seed
    outs:
      - data/models/kfold/folds.json:
          cache: false
    metrics:
      - data/models/kfold/kfold.json:
          cache: false
  train:
    cmd: damwatch detect train --data data/detector/train --val data/detector/val --out data/models
    deps:
      - data/detector/train
      - data/detector/val
      - data/models/kfold/kfold.json
      - damwatch/detect
      - damwatch/__init__.py
      - damwatch/atomic.py
      - damwatch/dataset.py
      - damwatch/errors.py
      - damwatch/localise/__init__.py
      - damwatch/localise/detections.py
      - damwatch/plots.py
      - damwatch/progress.py
      - damwatch/store.py
    params:
      - detect.predict.iou_thres  # the validation curve's overlap suppression
      - detect.epochs  # the shipped model's length (a fold's is detect.kfold.epochs)
      - detect.extended_from_epochs
      - params.yaml: *training
    outs:
      - data/models/detector.safetensors:
          cache: false
      - data/models/detector.json:
          cache: false
    plots:
      - data/models/metrics.csv:
          cache: false
          x: epoch
          y: loss
  evaluate:
    cmd: damwatch detect evaluate --weights data/models/detector.safetensors --data data/detector/test
      --out data/models/evaluation.json
    deps:
      - data/models/detector.safetensors
      - data/models/detector.json
      - data/detector/test
      - damwatch/detect
      - damwatch/__init__.py
      - damwatch/atomic.py
      - damwatch/dataset.py
      - damwatch/errors.py
      - damwatch/localise/__init__.py
      - damwatch/localise/detections.py
      - damwatch/plots.py
      - damwatch/progress.py
      - damwatch/store.py
    params:
      - detect.predict.iou_thres
      - detect.predict.max_det
    metrics:
      - data/models/evaluation.json:
          cache: false
    outs:
      - data/models/evaluation_pr.png:
          cache: false
      - data/models/evaluation_pr.svg:
          cache: false

plots:  # the training curve beside the validation curve (dvc plots show)
  - training and validation per epoch:
      x: epoch
      y:
        data/models/metrics.csv: [loss, val_map50]
