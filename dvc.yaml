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
  report:
    cmd: python -m stages.report
    deps:
      - stages/report.py
      - pipeline/report
      - datasets/simulate/events.parquet
      - reports/metrics/simulate.json
    outs:
      - reports/report.html:
          cache: false
