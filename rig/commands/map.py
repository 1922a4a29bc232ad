"""``rig map``: the pixel -> playfield mapping, from fiducials or from points a person picked.

With the project's ArUco fiducials on the playfield it grabs one frame, finds the markers of
the playfield's layout (``pipeline.camera.fiducials``), undistorts their corners with the
calibrated camera model and fits the homography to the playfield plane. A machine without
them gives ``--points FILE`` (>= 4 pixel <-> playfield pairs) or ``--corners`` with
``--size`` (``pipeline.camera.points``), fitted the same way. ``--mask-polygon`` stores where
the ball may be in the mapping. The result is the ``--mapping`` file that ``collect``,
``control``, ``infer`` and ``replay`` take.
"""

from __future__ import annotations

from rig.commands.common import CommandError, loop_profile, make_renderer, open_source

INCH = 0.0254


def run(args) -> int:
    """Find the mapping, save it; prints how well it fits and the scale it found."""
    if args.size is not None and args.corners is None:
        raise CommandError("--size goes with --corners (the playfield's corners in pixels)")
    if args.corners is not None and args.size is None:
        raise CommandError(
            "--corners needs --size WxH: the playfield's width and height in metres (or WxHin)"
        )
    if args.points is not None or args.corners is not None:
        return _from_points(args)
    if args.image_size is not None:
        raise CommandError("--image-size goes with --points or --corners")
    return _from_fiducials(args)


def _from_fiducials(args) -> int:
    from pipeline.camera.fiducials import FiducialError, find_mapping
    from pipeline.camera.mapping import PlayfieldMapping
    from pipeline.camera.model import CameraModel, CameraModelError

    profile = loop_profile(args)
    source, _ = open_source(args, None, profile, renderer=make_renderer(args, profile))
    try:
        if source.renderer is not None and args.camera_model is None:
            model = source.renderer.model  # the synthetic camera knows its own lens
            frame = source.renderer.empty_frames(1)[0]
        else:
            # A calibrated model maps through the lens as `rig calibrate` measured it, on
            # the simulator too (the rehearsal's real-machine workflow); its size is checked
            # against the frame's below.
            if args.camera_model is None:
                raise CommandError("--camera-model camera.yaml is needed (from `rig calibrate`)")
            try:
                model = CameraModel.load(args.camera_model)
            except CameraModelError as e:
                raise CommandError(str(e)) from e
            if source.renderer is not None:
                frame = source.renderer.empty_frames(1)[0]
            else:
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
    polygon = _polygon(args, model.image_size)
    try:
        mapping: PlayfieldMapping = find_mapping(frame.image, model, source_playfield(profile))
    except FiducialError as e:
        raise CommandError(str(e)) from e
    if polygon is not None:
        mapping = PlayfieldMapping(mapping.camera, mapping.homography, mapping.fit_rms_m, polygon)
    mapping.save(args.out)
    pf = source_playfield(profile)
    mid = ((pf.flippers["left"].pivot[0] + pf.flippers["right"].pivot[0]) / 2, 0.0)
    scale = mapping.scale_m_per_px(mid) / INCH
    print(f"rig map: {scale:.4f} in/px between the flippers -> {args.out}")
    return 0


def _from_points(args) -> int:
    """``--points`` or ``--corners``: fit, check, save (nothing is written on a refusal)."""
    from pipeline.camera.mapping import PlayfieldMapping
    from pipeline.camera.points import (
        PointsError,
        assumed_camera,
        corner_points,
        fit_points,
        load_points,
        parse_corners,
        parse_size,
    )

    model = _camera_model(args)
    size = _image_size(args, model)
    try:
        if args.points is not None:
            pairs = load_points(args.points)
        else:
            pairs = corner_points(parse_corners(args.corners), parse_size(args.size), "--corners")
        fit = fit_points(pairs, model if model is not None else assumed_camera(size))
    except PointsError as e:
        raise CommandError(str(e)) from None
    polygon = _polygon(args, size)
    mapping = fit.mapping
    if polygon is not None:
        mapping = PlayfieldMapping(mapping.camera, mapping.homography, mapping.fit_rms_m, polygon)
    mapping.save(args.out)
    centre = tuple(pairs.playfield.mean(axis=0))
    scale = mapping.scale_m_per_px(centre) / INCH
    n = len(pairs.pixels)
    print(
        f"rig map: {n} points, reprojection RMS {fit.rms_px:.2f} px / {1000 * fit.rms_m:.2f} mm,"
        f" {scale:.4f} in/px at their centre -> {args.out}"
    )
    if fit.exact:
        print(
            "rig map: 4 points fit exactly, so the RMS checks nothing: 6 or more spread over "
            "the playfield check each other"
        )
    if model is None:
        print(
            "rig map: no --camera-model: lens distortion is ignored (a wide lens maps a few px "
            "off towards the image edges); `rig calibrate` gives a model"
        )
    if polygon is not None:
        print(f"rig map: mask polygon of {len(polygon)} points saved in the mapping")
    return 0


def _camera_model(args):
    """The calibrated model of ``--camera-model``, or None."""
    from pipeline.camera.model import CameraModel, CameraModelError

    if args.camera_model is None:
        return None
    try:
        return CameraModel.load(args.camera_model)
    except CameraModelError as e:
        raise CommandError(f"--camera-model {e}") from None


def _image_size(args, model) -> tuple[int, int]:
    """(W, H) of the frames the points were picked in: the camera model's, ``--image-size``,
    or one frame's from ``--camera``."""
    if model is not None:
        if args.image_size is not None and tuple(args.image_size) != model.image_size:
            w, h = args.image_size
            raise CommandError(
                f"--image-size {w}x{h} contradicts --camera-model {args.camera_model} "
                f"({model.image_width}x{model.image_height}): pick the points at the size "
                "the camera was calibrated at"
            )
        return model.image_size
    if args.image_size is not None:
        return tuple(args.image_size)
    profile = loop_profile(args)
    source, _ = open_source(args, None, profile, renderer=make_renderer(args, profile))
    try:
        frame = source.camera.grab()
    finally:
        source.camera.close()
    image = getattr(frame, "image", None)
    if image is None or image.size == 0:
        raise CommandError(
            "the image size is unknown: give --image-size WxH (of the frames the points were "
            "picked in), --camera-model, or a --camera to grab a frame from"
        )
    return image.shape[1], image.shape[0]


def _polygon(args, image_size):
    """``--mask-polygon``'s (N, 2) pixels checked against the image, or None."""
    from pipeline.camera.points import PointsError, load_polygon

    if args.mask_polygon is None:
        return None
    try:
        return load_polygon(args.mask_polygon, image_size)
    except PointsError as e:
        raise CommandError(f"--mask-polygon {e}") from None


def source_playfield(profile):
    """The loop profile's playfield (``--playfield``; its fiducial layout is what the frame
    must show)."""
    from pipeline.playfield import load_playfield

    try:
        return load_playfield(profile.playfield)
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(f"--playfield {profile.playfield}: {e}") from None
