"""pinball-lab library: simulator, perception, estimation, models, control and reports."""
