simulate:
  seed: 20261213
  playfields: [default, wide_body]
  games_per_playfield: 4
  max_game_seconds: 120
  decision_hz: 50

sim:
  dt: 0.001

# Model-free learning of thesis chapter 3 (stages rl_*). budget: small fits all RL stages in
# a few minutes of a 2-core CPU; thesis runs the thesis' own budgets (2e6 image samples,
# 5e5 feature samples, 50 evaluation games per save point, 1000 s long games).
rl:
  seed: 7
  budget: small
  playfield: default
  decision_hz: 50
  target: A
  incentive_c: 1.0
  image: {samples: 4000, save_every: 1000, eval_games: 5}
  features: {samples: 10000, save_every: 2000, eval_games: 10}
  modular: {samples: 6000, save_every: 2000, eval_games: 5}
  long_game_s: 60
  long_game_points: 3

# Camera calibration from ChArUco views (stage calibrate). source: synthetic renders views of
# the board from synthetic_camera (a wide-angle 2048x1140 overhead camera) at random poses;
# a folder path calibrates from the photos in it instead.
calibrate:
  source: synthetic
  seed: 11
  views: 10
  board: {squares_x: 5, squares_y: 7, square_length: 0.04, marker_length: 0.02,
          dictionary: DICT_6X6_250, legacy: false}
  synthetic_camera: {width: 2048, height: 1140, fx: 1150.0, fy: 1150.0, cx: 1024.0, cy: 570.0,
                     distortion: [-0.30, 0.10, 0.0, 0.0, -0.015]}
