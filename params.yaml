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
