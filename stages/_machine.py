"""The simulated machine's full perception path as params.yaml describes it, for the stages
that run shots with ``collect.perception: tracker`` (collect, evaluate).

It is the machine the tracking stage measures: the synthetic camera of ``camera:`` with the
background stage's seed (its lamp patterns and art), the background stage's saved GMM, the
GI compensation when that model was fitted on GI-normalised frames, ``tracker:``, and the
rim-bias correction of ``tracking.rim_bias`` (measured when the path is built). The
result is a JSON string of :func:`rig.perception.build_tracker_path` keyword arguments:
hashable and picklable, so each worker process builds the path once
(:func:`rig.perception.shared_tracker_path`, tens of seconds).
"""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.camera.synthetic import SyntheticCameraParams
from pipeline.params import load_section
from pipeline.vision.tracker import TrackerParams
from stages.background import MODEL_PATH, BackgroundParams
from stages.tracking import TrackingParams


def tracker_machine(params_path: Path, root: Path) -> str:
    """``build_tracker_path`` keyword arguments (JSON) of the machine of ``params_path``;
    its background model is read from ``root`` (a ValueError when the stage has not run)."""
    bg = load_section(params_path, "background", BackgroundParams)
    model = Path(root) / MODEL_PATH
    if not model.is_file():
        raise ValueError(
            f"{model} is missing: perception 'tracker' uses the background stage's model; "
            "run `dvc repro background` (or python -m stages.background) first"
        )
    cam = load_section(params_path, "camera", SyntheticCameraParams)
    tracker = load_section(params_path, "tracker", TrackerParams)
    rim = load_section(params_path, "tracking", TrackingParams).rim_bias
    machine = {
        "seed": bg.seed,
        "camera": cam.model_dump(mode="json"),
        "background": str(model),
        "gi_compensation": bg.gi_normalise,
        "tracker": tracker.model_dump(mode="json"),
    }
    if rim.correct:  # the tracker as the tracking stage measures it: corrected alike
        machine["rim_bias"] = rim.measure_kwargs()
    return json.dumps(machine, sort_keys=True)
