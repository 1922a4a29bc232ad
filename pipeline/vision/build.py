"""The ONE way to build the ball tracker, for the stages and every rig command alike.

A tracker needs the camera's playfield mapping, the image size, the background model and the
loop profile's perception settings (:class:`pipeline.profile.PerceptionSettings`): its
tuning, the GI gain compensation in front of the model, and the chrome rim's centre
correction. :func:`build_tracker` puts them together; a model fitted on GI-normalised frames
(``gi_normalised``) must meet a profile that compensates GI, and the other way round, or
the tracker calls half the table foreground (a model fitted once sees the GI drift).
"""

from __future__ import annotations

from pipeline.vision.illumination import GainCompensated
from pipeline.vision.tracker import BallTracker, TrackerParams, geometry_from_playfield


def tracker_on(pf, mapping, shape, model, params: TrackerParams | None = None, rim_bias=None,
               debug_dir=None) -> BallTracker:  # fmt: skip
    """A :class:`BallTracker` for images of ``shape`` (H, W) of ``pf`` through ``mapping``
    (a PlayfieldMapping) on the background ``model`` as it is."""
    geo = geometry_from_playfield(pf, mapping, tuple(shape))
    # The ball's image centre is its centre's, one radius above the playfield (parallax).
    ball = mapping.at_height(pf.ball.radius)
    return BallTracker(model, geo, params, mapping=ball, debug_dir=debug_dir, rim_bias=rim_bias)


def compensated(model, settings):
    """``model`` as the profile's ``settings`` use it: behind the GI gain correction when
    ``settings.gi_compensation``; a ValueError when the model was fitted the other way."""
    fitted = getattr(model, "gi_normalised", None)
    if fitted is not None and bool(fitted) != settings.gi_compensation:
        how = "on GI-normalised frames" if fitted else "on raw frames"
        raise ValueError(
            f"the background model was fitted {how} but loop.perception.gi_compensation is "
            f"{settings.gi_compensation}: fit it again with the same profile "
            "(`rig background`, or the background stage)"
        )
    if settings.gi_compensation and not isinstance(model, GainCompensated):
        return GainCompensated(model)
    return model


def build_tracker(pf, mapping, shape, model, settings, rim_bias=None, debug_dir=None):
    """The tracker of the loop profile's perception ``settings`` (see the module doc)."""
    return tracker_on(
        pf, mapping, shape, compensated(model, settings), settings.tracker, rim_bias, debug_dir
    )
