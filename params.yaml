simulate:
  seed: 20261213
  playfields: [default, wide_body]
  games_per_playfield: 4
  max_game_seconds: 120
  decision_hz: 50

sim:
  dt: 0.001
