"""``rig map``: the pixel -> playfield mapping from the ArUco fiducials on the playfield.

Grabs one frame, finds the markers of the playfield's layout (``pipeline.camera.fiducials``),
undistorts their corners with the calibrated camera model and fits the homography to the
playfield plane. The result is the ``--mapping`` file that ``collect``, ``control``,
``infer`` and ``replay`` take.
"""

from __future__ import annotations

from rig.commands.common import CommandError, loop_profile, make_renderer, open_source


def run(args) -> int:
    """Grab a frame, find the mapping, save it; prints the scale it found."""
    from pipeline.camera.fiducials import FiducialError, find_mapping
    from pipeline.camera.mapping import PlayfieldMapping
    from pipeline.camera.model import CameraModel, CameraModelError

    profile = loop_profile(args)
    source, _ = open_source(args, None, profile, renderer=make_renderer(args, profile))
    try:
        if source.renderer is not None:
            model = source.renderer.model  # the synthetic camera knows its own lens
            frame = source.renderer.empty_frames(1)[0]
        else:
            if args.camera_model is None:
                raise CommandError("--camera-model camera.yaml is needed (from `rig calibrate`)")
            try:
                model = CameraModel.load(args.camera_model)
            except CameraModelError as e:
                raise CommandError(str(e)) from e
            frame = source.camera.grab()
            if frame is None or frame.image.size == 0:
                raise CommandError("the camera gave no frame with pixels to find the markers in")
    finally:
        source.camera.close()
    if frame.image.shape[1::-1] != tuple(model.image_size):
        raise CommandError(
            f"frame is {frame.image.shape[1]}x{frame.image.shape[0]} but the camera model is "
            f"{model.image_width}x{model.image_height}: calibrate at the capture resolution"
        )
    try:
        mapping: PlayfieldMapping = find_mapping(frame.image, model, source_playfield(profile))
    except FiducialError as e:
        raise CommandError(str(e)) from e
    mapping.save(args.out)
    pf = source_playfield(profile)
    mid = ((pf.flippers["left"].pivot[0] + pf.flippers["right"].pivot[0]) / 2, 0.0)
    scale = mapping.scale_m_per_px(mid) / 0.0254
    print(f"rig map: {scale:.4f} in/px between the flippers -> {args.out}")
    return 0


def source_playfield(profile):
    """The loop profile's playfield (``--playfield``; its fiducial layout is what the frame
    must show)."""
    from pipeline.playfield import load_playfield

    try:
        return load_playfield(profile.playfield)
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(f"--playfield {profile.playfield}: {e}") from None
