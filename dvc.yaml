stages:
  simulate:
    cmd: python -m stages.simulate
    deps:
      - stages/simulate.py
      - pipeline/sim
      - pipeline/playfield.py
      - playfields
    params:
      - simulate
      - sim
    outs:
      - datasets/simulate/events.parquet
    metrics:
      - reports/metrics/simulate.json:
          cache: false
  rl_image:
    cmd: python -m stages.rl_image
    deps:
      - stages/rl_image.py
      - stages/_rl_stage.py
      - pipeline/rl
      - pipeline/sim
      - playfields
    params:
      - rl
    outs:
      - datasets/rl/image
    metrics:
      - reports/metrics/rl_image.json:
          cache: false
  rl_features:
    cmd: python -m stages.rl_features
    deps:
      - stages/rl_features.py
      - stages/_rl_stage.py
      - pipeline/rl
      - pipeline/sim
      - playfields
    params:
      - rl
    outs:
      - datasets/rl/features
    metrics:
      - reports/metrics/rl_features.json:
          cache: false
  rl_modular:
    cmd: python -m stages.rl_modular
    deps:
      - stages/rl_modular.py
      - stages/_rl_stage.py
      - pipeline/rl
      - pipeline/sim
      - playfields
    params:
      - rl
    outs:
      - datasets/rl/modular
    metrics:
      - reports/metrics/rl_modular.json:
          cache: false
  rl_peer:
    cmd: python -m stages.rl_peer
    deps:
      - stages/rl_peer.py
      - stages/_rl_stage.py
      - pipeline/rl
      - pipeline/sim
      - playfields
    params:
      - rl
    outs:
      - datasets/rl/peer
    metrics:
      - reports/metrics/rl_peer.json:
          cache: false
  calibrate:
    cmd: python -m stages.calibrate
    deps:
      - stages/calibrate.py
      - pipeline/camera
    params:
      - calibrate
    outs:
      - datasets/calibration/camera.yaml
    metrics:
      - reports/metrics/calibrate.json:
          cache: false
  report:
    cmd: python -m stages.report
    deps:
      - stages/report.py
      - pipeline/report
      - datasets/simulate/events.parquet
      - reports/metrics/simulate.json
      - reports/metrics/calibrate.json
      - datasets/rl/image
      - datasets/rl/features
      - datasets/rl/modular
      - datasets/rl/peer
    outs:
      - reports/index.html:
          cache: false
