# What `dvc repro` runs: today the twin's control pairs and the transformation fitted
# from them (a Prefect flow); the detector's dataset and training stages are to join it.
# Every stage runs a damwatch command and params.yaml feeds both; `dvc repro` re-runs
# the stages whose inputs or params sections changed.
stages:
  synth:
    cmd: damwatch synth --mode pairs --out data/raw/demo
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
    params:
      - transform
    outs:
      - data/interim/transform.json
