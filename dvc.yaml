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
      - reports/details/simulate.json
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
      - reports/details/rl_image.json
      - reports/plots/rl_image:
          cache: false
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
      - reports/details/rl_features.json
      - reports/plots/rl_features:
          cache: false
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
      - reports/details/rl_modular.json
      - reports/plots/rl_modular:
          cache: false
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
      - reports/details/rl_peer.json
      - reports/plots/rl_peer:
          cache: false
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
      - reports/details/calibrate.json
    metrics:
      - reports/metrics/calibrate.json:
          cache: false
  report:
    cmd: python -m stages.report
    deps:
      - stages/report.py
      - pipeline/report
      - datasets/simulate/events.parquet
      - reports/details/simulate.json
      - reports/details/calibrate.json
      - datasets/rl/image
      - datasets/rl/features
      - datasets/rl/modular
      - datasets/rl/peer
      - datasets/tracking/frames.parquet
      - reports/details/tracking.json
      - reports/details/label.json
      - reports/details/pca.json
      - datasets/pca/points.parquet
      - reports/details/tune.json
      - reports/details/train.json
      - datasets/models/polynomial.npz
      - datasets/models/svr.npz
      - datasets/models/mlp.npz
      - datasets/models/curves.json
      - datasets/evaluation/shots.parquet
      - reports/details/evaluate.json
      - pipeline/report/rehearsal.py
      # the dress rehearsal's figures (make rehearsal; kept in git)
      - reports/rehearsal.json
      # the thesis-budget RL runs (make thesis-budget; kept in git) and what judges them
      - reports/thesis-budget
      - pipeline/rl/findings.py
      # "What the system sees" (pipeline/report/pictures.py): drawn at report time, a camera
      # frame tracked by the loop's tracker, a ChArUco view, a shot per start; the tuning history
      - pipeline/provenance.py
      - pipeline/camera
      - pipeline/vision
      - pipeline/sim
      - playfields
      - datasets/background/model.npz
      - datasets/tracking/rim_bias.json
      - datasets/calibration/camera.yaml
      - datasets/labels/shots.parquet
      - datasets/labels/tracks.parquet
      - datasets/tune/studies.json
      - tests/data/charuco-opencv-tutorial/img_00.jpg
    params:
      - camera
      - loop
      - background
      - calibrate
    outs:
      - reports/index.html:
          cache: false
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
      - reports/details/collect.json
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
      - reports/details/label.json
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
      - reports/details/pca.json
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
      - reports/details/tune.json
      - reports/plots/tune:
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
      - reports/details/train.json
      - reports/plots/train:
          cache: false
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
      - reports/details/evaluate.json
      - reports/plots/evaluate:
          cache: false
    metrics:
      - reports/metrics/evaluate.json:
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
      - reports/details/background.json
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
      - reports/details/tracking.json
      - reports/plots/tracking:
          cache: false
    metrics:
      - reports/metrics/tracking.json:
          cache: false
  learned_tracker:
    cmd: python -m stages.learned_tracker
    deps:
      - stages/learned_tracker.py
      - pipeline/profile.py
      - pipeline/vision
      - pipeline/estimation
      - pipeline/camera
      - pipeline/sim
      - pipeline/rl/checkpoint.py
      - pipeline/playfield.py
      - playfields
    params:
      - learned_tracker
      - loop.playfield
      - loop.camera_hz
      - loop.perception
      - background
      - camera
    outs:
      - datasets/learned_tracker/model.pt
      - reports/details/learned_tracker.json
    metrics:
      - reports/metrics/learned_tracker.json:
          cache: false

# The curves people compare between experiments: `dvc plots show`, `dvc plots diff <exp1> <exp2>`.
# Their data are small CSV files the stages write under reports/plots/<stage>/ (git-tracked,
# so every commit and experiment has them); .dvc/plots/offline.html (plots.html_template in
# .dvc/config) renders them without a network; templates linear_logy and scatter_logy (DVC's
# linear and scatter with a log y axis) are beside it in .dvc/plots/.
plots:
  - rl_features_eval_return:
      title: "rl_features: evaluation return per save point (epsilon 0.05, seed mean; +holding: ablation)"
      template: linear
      x: samples
      y:
        reports/plots/rl_features/features_none.csv: eval_eps_mean_return
        reports/plots/rl_features/features_field.csv: eval_eps_mean_return
        reports/plots/rl_features/features_horizontal.csv: eval_eps_mean_return
        reports/plots/rl_features/features_none+holding.csv: eval_eps_mean_return
        reports/plots/rl_features/features_field+holding.csv: eval_eps_mean_return
        reports/plots/rl_features/features_horizontal+holding.csv: eval_eps_mean_return
      x_label: "samples"
      y_label: "mean evaluation return"
  - rl_features_eval_hits:
      title: "rl_features: evaluation hit rate per save point (epsilon 0.05, seed mean; +holding: ablation)"
      template: linear
      x: samples
      y:
        reports/plots/rl_features/features_none.csv: eval_eps_hit_rate
        reports/plots/rl_features/features_field.csv: eval_eps_hit_rate
        reports/plots/rl_features/features_horizontal.csv: eval_eps_hit_rate
        reports/plots/rl_features/features_none+holding.csv: eval_eps_hit_rate
        reports/plots/rl_features/features_field+holding.csv: eval_eps_hit_rate
        reports/plots/rl_features/features_horizontal+holding.csv: eval_eps_hit_rate
      x_label: "samples"
      y_label: "evaluation hit rate"
  - rl_features_train_return:
      title: "rl_features: training-episode return (mean over seeds per span of samples)"
      template: linear
      x: samples
      y:
        reports/plots/rl_features/features_none_episodes.csv: return
        reports/plots/rl_features/features_field_episodes.csv: return
        reports/plots/rl_features/features_horizontal_episodes.csv: return
        reports/plots/rl_features/features_none+holding_episodes.csv: return
        reports/plots/rl_features/features_field+holding_episodes.csv: return
        reports/plots/rl_features/features_horizontal+holding_episodes.csv: return
      x_label: "samples at the episode's end"
      y_label: "episode return"
  - rl_image_eval_return:
      title: "rl_image: evaluation return per save point (epsilon 0.05, mean over seeds)"
      template: linear
      x: samples
      y:
        reports/plots/rl_image/image.csv: eval_eps_mean_return
      x_label: "samples"
      y_label: "mean evaluation return"
  - rl_image_eval_hits:
      title: "rl_image: evaluation hit rate per save point (epsilon 0.05, mean over seeds)"
      template: linear
      x: samples
      y:
        reports/plots/rl_image/image.csv: eval_eps_hit_rate
      x_label: "samples"
      y_label: "evaluation hit rate"
  - rl_image_train_return:
      title: "rl_image: training-episode return"
      template: linear
      x: samples
      y:
        reports/plots/rl_image/image_episodes.csv: return
      x_label: "samples at the episode's end"
      y_label: "episode return"
  - rl_modular_eval_return:
      title: "rl_modular: evaluation return per save point (epsilon 0.05, seed mean; +holding: ablation)"
      template: linear
      x: samples
      y:
        reports/plots/rl_modular/cradle.csv: eval_eps_mean_return
        reports/plots/rl_modular/shoot_from_cradle.csv: eval_eps_mean_return
        reports/plots/rl_modular/direct.csv: eval_eps_mean_return
        reports/plots/rl_modular/cradle+holding.csv: eval_eps_mean_return
        reports/plots/rl_modular/shoot_from_cradle+holding.csv: eval_eps_mean_return
        reports/plots/rl_modular/direct+holding.csv: eval_eps_mean_return
      x_label: "samples"
      y_label: "mean evaluation return"
  - rl_modular_eval_hits:
      title: "rl_modular: evaluation hit rate per save point (epsilon 0.05, seed mean; +holding: ablation)"
      template: linear
      x: samples
      y:
        reports/plots/rl_modular/cradle.csv: eval_eps_hit_rate
        reports/plots/rl_modular/shoot_from_cradle.csv: eval_eps_hit_rate
        reports/plots/rl_modular/direct.csv: eval_eps_hit_rate
        reports/plots/rl_modular/cradle+holding.csv: eval_eps_hit_rate
        reports/plots/rl_modular/shoot_from_cradle+holding.csv: eval_eps_hit_rate
        reports/plots/rl_modular/direct+holding.csv: eval_eps_hit_rate
      x_label: "samples"
      y_label: "evaluation hit rate"
  - rl_modular_train_return:
      title: "rl_modular: training-episode return (mean over seeds per span of samples)"
      template: linear
      x: samples
      y:
        reports/plots/rl_modular/cradle_episodes.csv: return
        reports/plots/rl_modular/shoot_from_cradle_episodes.csv: return
        reports/plots/rl_modular/direct_episodes.csv: return
        reports/plots/rl_modular/cradle+holding_episodes.csv: return
        reports/plots/rl_modular/shoot_from_cradle+holding_episodes.csv: return
        reports/plots/rl_modular/direct+holding_episodes.csv: return
      x_label: "samples at the episode's end"
      y_label: "episode return"
  - rl_peer_eval_return:
      title: "rl_peer: evaluation return per save point (greedy, mean over seeds)"
      template: linear
      x: samples
      y:
        reports/plots/rl_peer/ours.csv: eval_mean_return
        reports/plots/rl_peer/sb3_dqn.csv: eval_mean_return
      x_label: "samples"
      y_label: "mean evaluation return"
  - rl_peer_eval_hits:
      title: "rl_peer: evaluation hit rate per save point (greedy, mean over seeds)"
      template: linear
      x: samples
      y:
        reports/plots/rl_peer/ours.csv: eval_hit_rate
        reports/plots/rl_peer/sb3_dqn.csv: eval_hit_rate
      x_label: "samples"
      y_label: "evaluation hit rate"
  - rl_peer_train_return:
      title: "rl_peer: training-episode return"
      template: linear
      x: samples
      y:
        reports/plots/rl_peer/ours_episodes.csv: return
      x_label: "samples at the episode's end"
      y_label: "episode return"
  - mlp_loss_beta1:
      title: "MLP training curve, beta1 (Figure 5.11)"
      template: linear_logy
      x: epoch
      y:
        reports/plots/train/mlp_curves.csv: [beta1_train, beta1_validation]
      x_label: "epoch"
      y_label: "MSE of beta1, log scale"
  - mlp_loss_beta0:
      title: "MLP training curve, beta0"
      template: linear_logy
      x: epoch
      y:
        reports/plots/train/mlp_curves.csv: [beta0_train, beta0_validation]
      x_label: "epoch"
      y_label: "MSE of beta0 (m^2), log scale"
  - tune_best:
      title: "optuna: best validation relative MSE so far"
      template: linear_logy
      x: trial
      y:
        reports/plots/tune/polynomial.csv: best_value
        reports/plots/tune/svr.csv: best_value
        reports/plots/tune/mlp.csv: best_value
      x_label: "trial"
      y_label: "best relative MSE (log scale)"
  - tune_trials:
      title: "optuna: every trial's validation relative MSE"
      template: scatter_logy
      x: trial
      y:
        reports/plots/tune/polynomial.csv: value
        reports/plots/tune/svr.csv: value
        reports/plots/tune/mlp.csv: value
      x_label: "trial"
      y_label: "relative MSE (log scale)"
  - hit_rate_vs_train_size:
      title: "MLP + A-SAC hit rate vs training-set size"
      template: linear
      x: train_shots
      y:
        reports/plots/evaluate/train_size.csv: hit_rate
      x_label: "training shots per start"
      y_label: "hit rate"
  - error_vs_train_size:
      title: "MLP + A-SAC mean |error| vs training-set size"
      template: linear
      x: train_shots
      y:
        reports/plots/evaluate/train_size.csv: mean_abs_error_in
      x_label: "training shots per start"
      y_label: "mean abs error (in)"
  - tracking_error_vs_speed:
      title: "tracking: centroid RMS vs ball speed"
      template: linear
      x: speed_mps
      y:
        reports/plots/tracking/gmm.csv: centroid_rms_px
        reports/plots/tracking/averaging.csv: centroid_rms_px
        reports/plots/tracking/mog2.csv: centroid_rms_px
      x_label: "ball speed (m/s, bin centre)"
      y_label: "centroid RMS (px)"
  - tracking_detection_vs_speed:
      title: "tracking: detection rate vs ball speed"
      template: linear
      x: speed_mps
      y:
        reports/plots/tracking/gmm.csv: detection_rate
        reports/plots/tracking/averaging.csv: detection_rate
        reports/plots/tracking/mog2.csv: detection_rate
      x_label: "ball speed (m/s, bin centre)"
      y_label: "detection rate"
