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
      - datasets/tracking/frames.parquet
      - reports/tracking.json
      - reports/metrics/label.json
      - reports/metrics/pca.json
      - datasets/pca/points.parquet
      - reports/metrics/tune.json
      - reports/metrics/train.json
      - datasets/models/polynomial.npz
      - datasets/models/svr.npz
      - datasets/models/mlp.npz
      - datasets/models/curves.json
      - datasets/evaluation/shots.parquet
      - reports/metrics.json
      - pipeline/report/rehearsal.py
      # the dress rehearsal's figures (make rehearsal; kept in git)
      - reports/rehearsal.json
    outs:
      - reports/index.html:
          cache: false
    plots:
      - reports/plots/errors.csv:
          cache: false
          template: scatter
          x: shot
          y: error_in
      - reports/plots/hit_rate_vs_train_size.csv:
          cache: false
          x: train_shots
          y: hit_rate
  collect:
    cmd: python -m stages.collect
    deps:
      - stages/collect.py
      - rig/session.py
      - rig/loop.py
      - rig/perception.py
      - rig/actuators
      - rig/cameras/sim.py
      - rig/recorder.py
      - rig/schemas.py
      - pipeline/profile.py
      - pipeline/shots
      - pipeline/control
      - pipeline/sim
      - pipeline/playfield.py
      - pipeline/estimation
      - playfields
      # source sessions: the recorded sessions (collect.sessions lives under sessions/)
      - sessions
      # loop.perception.kind tracker: the synthetic camera, the tracker and the background
      # stage's model (declared with truth_noise too)
      - pipeline/camera
      - pipeline/vision
      - datasets/background/model.npz
    params:
      - loop
      - collect
      - camera
      - background.seed
    outs:
      - datasets/shots/shots.parquet
      - datasets/shots/tracks.parquet
      - datasets/shots/recordings
    metrics:
      - reports/metrics/collect.json:
          cache: false
  label:
    cmd: python -m stages.label
    deps:
      - stages/label.py
      - pipeline/profile.py
      - pipeline/shots/labels.py
      - pipeline/shots/launch.py
      - pipeline/shots/deming.py
      - pipeline/shots/schema.py
      - pipeline/estimation/kalman.py
      - pipeline/playfield.py
      - playfields
      - datasets/shots/shots.parquet
      - datasets/shots/tracks.parquet
    params:
      - loop
    outs:
      - datasets/labels/shots.parquet
      - datasets/labels/tracks.parquet
    metrics:
      - reports/metrics/label.json:
          cache: false
  pca:
    cmd: python -m stages.pca
    deps:
      - stages/pca.py
      - pipeline/models/pca.py
      - pipeline/shots/labels.py
      - datasets/labels/shots.parquet
    params:
      - pca
    outs:
      - datasets/pca/points.parquet
    metrics:
      - reports/metrics/pca.json:
          cache: false
  tune:
    cmd: python -m stages.tune
    deps:
      - stages/tune.py
      - pipeline/models
      - datasets/labels/shots.parquet
    params:
      - tune
    outs:
      - datasets/tune/best.json
      - datasets/tune/studies.json
      # the optuna journal: kept between runs so that a stopped study resumes
      - datasets/tune/journal.log:
          persist: true
    metrics:
      - reports/metrics/tune.json:
          cache: false
  train:
    cmd: python -m stages.train
    deps:
      - stages/train.py
      - stages/label.py
      - pipeline/models
      - pipeline/datafile.py
      - pipeline/profile.py
      - datasets/labels/shots.parquet
      - datasets/tune/best.json
    params:
      - train
    outs:
      # controller bundles: predictor + the labels' loop profile + playfield + provenance
      - datasets/models/polynomial.npz
      - datasets/models/svr.npz
      - datasets/models/mlp.npz
      - datasets/models/curves.json
    metrics:
      - reports/metrics/train.json:
          cache: false
  evaluate:
    cmd: python -m stages.evaluate
    deps:
      - stages/evaluate.py
      - stages/collect.py
      - stages/train.py
      - rig/session.py
      - rig/loop.py
      - rig/perception.py
      - rig/actuators
      - rig/cameras/sim.py
      - pipeline/profile.py
      - pipeline/control
      - pipeline/shots
      - pipeline/sim
      - pipeline/estimation
      - pipeline/models
      - pipeline/datafile.py
      - pipeline/playfield.py
      - playfields
      # the controller bundles carry the loop profile every shot runs under
      - datasets/models/polynomial.npz
      - datasets/models/svr.npz
      - datasets/models/mlp.npz
      - datasets/labels/shots.parquet
      - datasets/tune/best.json
      # recorded rig control sessions to judge (evaluate.sessions lives under sessions/)
      - sessions
      # loop.perception.kind tracker: the synthetic camera, the tracker and the background
      # stage's model (declared with truth_noise too)
      - pipeline/camera
      - pipeline/vision
      - datasets/background/model.npz
    params:
      - evaluate
      - train
      - camera
      - background.seed
    outs:
      - datasets/evaluation/shots.parquet
    metrics:
      - reports/metrics.json:
          cache: false
  background:
    cmd: python -m stages.background
    deps:
      - stages/background.py
      - pipeline/profile.py
      - pipeline/vision/background.py
      - pipeline/vision/illumination.py
      - pipeline/vision/steps.py
      - pipeline/camera
      - pipeline/playfield.py
      - playfields
    params:
      - background
      - camera
      - loop.playfield
      - loop.camera_hz
      - loop.perception.gi_compensation
    outs:
      - datasets/background/model.npz
      - datasets/background/averaging.npz
    metrics:
      - reports/metrics/background.json:
          cache: false
  tracking:
    cmd: python -m stages.tracking
    deps:
      - stages/tracking.py
      - stages/background.py
      - pipeline/vision
      - pipeline/estimation
      - pipeline/camera
      - pipeline/sim
      - pipeline/playfield.py
      - playfields
      - datasets/background/model.npz
      - datasets/background/averaging.npz
    params:
      - tracking
      - loop.playfield
      - loop.camera_hz
      - loop.perception
      - background
      - camera
    outs:
      - datasets/tracking/frames.parquet
      - datasets/tracking/rim_bias.json
    metrics:
      - reports/tracking.json:
          cache: false
