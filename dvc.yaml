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
