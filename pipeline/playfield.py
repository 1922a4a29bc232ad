"""Playfield definitions: the geometry, materials, targets and rules of one table.

A playfield is a YAML file under ``playfields/``. Coordinates are in the playfield frame of
DESIGN.md: origin at the left flipper pivot, x to the right, y up the playfield, metres.
Angles in the file end in ``_deg`` and are measured counter-clockwise from +x.

``load_playfield`` validates the whole file before anything is built from it; a bad file is
refused with a :class:`PlayfieldError` that names the file, the key and what is allowed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

PLAYFIELD_DIR = Path(__file__).resolve().parent.parent / "playfields"

Point = tuple[float, float]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
# Walls thinner than this let a 15 m/s ball cross a wall's centre line within one 1 ms step.
MIN_WALL_THICKNESS = 0.008
MAX_TABLE_M = 5.0


class PlayfieldError(ValueError):
    """A playfield file that cannot be used; the message names file, key and what is allowed."""


class _Strict(BaseModel):
    # Unknown keys are typos more often than not: refuse them instead of ignoring them. NaN
    # and infinity are no place, size or mass: every number of a playfield is finite.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Table(_Strict):
    # A real cabinet's playfield is about 0.5 m x 1.1 m; 5 m bounds any table there is.
    width: Annotated[float, Field(gt=0, le=MAX_TABLE_M)]
    length: Annotated[float, Field(gt=0, le=MAX_TABLE_M)]
    incline_deg: Annotated[float, Field(gt=0, lt=30)]
    gravity: Annotated[float, Field(gt=0, le=100)] = 9.8  # m/s^2; 9.8 on Earth
    # Inner edges of the cabinet in the playfield frame.
    x_min: float
    x_max: float
    y_min: float
    y_max: float

    @model_validator(mode="after")
    def _bounds_match_size(self) -> Table:
        if not math.isclose(self.x_max - self.x_min, self.width, abs_tol=1e-3):
            raise ValueError(f"x_max - x_min = {self.x_max - self.x_min:.4f} m must equal width")
        if not math.isclose(self.y_max - self.y_min, self.length, abs_tol=1e-3):
            raise ValueError(f"y_max - y_min = {self.y_max - self.y_min:.4f} m must equal length")
        return self

    @property
    def slope_gravity(self) -> float:
        """Component of gravity along the playfield plane, g sin(theta)."""
        return self.gravity * math.sin(math.radians(self.incline_deg))

    @property
    def normal_gravity(self) -> float:
        """Component of gravity pressing the ball onto the playfield, g cos(theta)."""
        return self.gravity * math.cos(math.radians(self.incline_deg))


class Physics(_Strict):
    dt: Annotated[float, Field(gt=0, le=0.001)] = 0.001
    # Coulomb friction between a sliding ball and the waxed playfield (VPX: 0.075-0.1).
    slide_friction: NonNegative = 0.09
    # Viscous loss of rolling and spin speed, 1/s (rolling resistance and air).
    rolling_damping: NonNegative = 0.01
    # Chipmunk solver iterations while nothing but the ball moves (contacts with static
    # shapes converge in a few), and while a flipper swings (bat, ball and pivot coupled).
    solver_iterations: Annotated[int, Field(ge=1, le=50)] = 4
    flipper_iterations: Annotated[int, Field(ge=1, le=50)] = 10
    # Largest ball travel per substep, as a fraction of (ball radius + half the thinnest wall).
    max_travel_fraction: Annotated[float, Field(gt=0, le=1)] = 0.5


class Ball(_Strict):
    # The standard steel ball: 27 mm (1 1/16 in) across, 80 g. The ranges hold every ball a
    # machine takes (a ceramic "powerball" is lighter, a magnum 1 3/16 in ball heavier).
    radius: Annotated[float, Field(ge=0.005, le=0.05)] = 0.0135
    mass: Annotated[float, Field(ge=0.005, le=1.0)] = 0.08


class Material(_Strict):
    elasticity: Annotated[float, Field(ge=0, le=1)]
    friction: NonNegative


class Coil(_Strict):
    """Solenoid model shared by the flippers (see pipeline.sim.flipper)."""

    torque: Positive  # full coil torque at the pivot, N m
    ramp_s: Positive = 0.030  # time from energising to full torque
    ramp_start_fraction: Annotated[float, Field(ge=0, le=1)] = 0.5
    hold_torque: Positive  # hold winding after end-of-stroke, N m
    return_torque: Positive  # return spring, N m
    eos_deg: Annotated[float, Field(gt=0, le=20)] = 6.0  # end-of-stroke switch before the stop
    eos_torque_fraction: Annotated[float, Field(ge=0, le=1)] = 0.5  # power cut at EOS
    stop_restitution: Annotated[float, Field(ge=0, le=1)] = 0.3  # momentum x -0.3 at the stop
    rest_restitution: Annotated[float, Field(ge=0, le=1)] = 0.2
    strength_sigma: NonNegative = 0.02  # relative per-shot variation of coil torque
    mass: Positive = 0.06
    moment: Positive = 1.2e-4  # about the pivot, kg m^2


class Flipper(_Strict):
    pivot: Point
    length: Positive  # pivot to tip centre
    base_radius: Positive
    tip_radius: Positive
    rest_deg: float
    up_deg: float
    material: str

    @model_validator(mode="after")
    def _shape(self) -> Flipper:
        if self.tip_radius > self.base_radius:
            raise ValueError("tip_radius must not exceed base_radius")
        if abs(self.up_deg - self.rest_deg) < 10 or abs(self.up_deg - self.rest_deg) > 90:
            raise ValueError("|up_deg - rest_deg| must lie in 10..90 degrees")
        return self

    @property
    def direction(self) -> int:
        """+1 when the flipper swings counter-clockwise to go up (the left one)."""
        return 1 if self.up_deg > self.rest_deg else -1


class Wall(_Strict):
    name: str
    points: Annotated[list[Point], Field(min_length=2)]
    thickness: Annotated[float, Field(ge=MIN_WALL_THICKNESS)] = 0.008
    material: str = "wood"
    closed: bool = False


class Gate(_Strict):
    """A one-way gate: a ball coming from its back passes it towards ``pass_deg``; on its
    face (the ``pass_deg`` side) the ball bounces, whichever way it moves."""

    name: str
    points: tuple[Point, Point]
    pass_deg: float
    material: str = "metal"


class Slingshot(_Strict):
    name: str
    points: Annotated[list[Point], Field(min_length=3, max_length=3)]
    kick_edge: tuple[int, int]  # indices of the two vertices of the kicking rubber
    kick_speed: NonNegative = 2.2
    material: str = "rubber"
    cooldown_s: NonNegative = 0.08


class Bumper(_Strict):
    name: str
    center: Point
    radius: Positive
    kick_speed: NonNegative = 0.8
    material: str = "rubber"
    cooldown_s: NonNegative = 0.05


class Target(_Strict):
    kind: Literal["stand", "ramp_entrance"]
    center: Point
    width: Positive
    facing_deg: float  # direction the face looks (its outward normal)
    material: str = "plastic"
    # ramp entrances: the ramp drop point the ball comes back at, e.g. "left.upper"
    returns_to: str | None = None


class Ramp(_Strict):
    """A ball guide that delivers a rolling ball onto a flipper (thesis 5.1.1).

    A ramp is a raised wire or plastic guide: a ball on it meets its ``walls``, a ball on
    the playfield passes under them. A ball dropped at a drop point is on the ramp until it
    crosses the ``exit`` line, where the ramp sets it down on the playfield.
    """

    flipper: Literal["left", "right"] = "left"
    drop_points: dict[Literal["upper", "middle", "lower"], Point]
    spread: NonNegative = 0.002  # std dev of the drop position, m
    walls: list[Wall] = []
    exit: tuple[Point, Point]


class Plunger(_Strict):
    ball_rest: Point  # ball centre resting on the plunger tip
    lane_width: Positive
    max_speed: Positive = 4.5  # launch speed at full pull, m/s
    pull_s: Positive = 1.0  # time to pull fully back


class Drain(_Strict):
    y: float  # the ball is lost when its centre passes below this line


class Fiducial(_Strict):
    """A square ArUco marker printed on the playfield, for the pixel -> playfield mapping."""

    id: Annotated[int, Field(ge=0)]  # marker id in the dictionary of pipeline.camera.fiducials
    center: Point
    size: Positive = 0.03  # side of the black square, m
    angle_deg: float = 0.0  # direction of the marker's top edge (its +x), CCW from +x


class Rules(_Strict):
    balls_per_game: Annotated[int, Field(ge=1)] = 3
    ramp_transit_s: NonNegative = 1.0


class Playfield(_Strict):
    name: str
    description: str = ""
    table: Table
    physics: Physics = Physics()
    ball: Ball = Ball()
    materials: dict[str, Material]
    coil: Coil
    flippers: dict[Literal["left", "right"], Flipper]
    walls: list[Wall]
    gates: list[Gate] = []
    slingshots: list[Slingshot] = []
    bumpers: list[Bumper] = []
    targets: dict[str, Target] = {}
    ramps: dict[str, Ramp] = {}
    plunger: Plunger
    drain: Drain
    starts: dict[str, Point] = {}
    # Area around the left flipper in which a flip changes the ball's path (thesis Fig 5.1).
    control_region: dict[Literal["left", "right"], list[Point]] = {}
    scoring: dict[str, int] = {}
    rules: Rules = Rules()
    # ArUco markers at known positions; empty: pipeline.camera.fiducials derives a layout.
    fiducials: list[Fiducial] = []
    source: str = ""  # file it was loaded from

    @model_validator(mode="after")
    def _references(self) -> Playfield:
        if set(self.flippers) != {"left", "right"}:
            raise ValueError("flippers must define exactly 'left' and 'right'")
        mats = sorted(self.materials)
        for where, mat in self._material_uses():
            if mat not in self.materials:
                raise ValueError(f"{where}.material '{mat}' is not defined; materials: {mats}")
        names = self.element_names()
        dupes = {n for n in names if names.count(n) > 1}
        if dupes:
            raise ValueError(f"element names must be unique; repeated: {sorted(dupes)}")
        for key in self.scoring:
            if key not in names:
                raise ValueError(f"scoring.{key} names no element; elements: {sorted(names)}")
        drops = {f"{r}.{d}" for r, ramp in self.ramps.items() for d in ramp.drop_points}
        for name, t in self.targets.items():
            if t.kind == "ramp_entrance" and t.returns_to not in drops:
                raise ValueError(
                    f"targets.{name}.returns_to '{t.returns_to}' must be a drop point: "
                    f"{sorted(drops)}"
                )
        return self

    @model_validator(mode="after")
    def _physically_possible(self) -> Playfield:
        # A file can be well-formed and still describe no table: a 5 m bat on a 0.5 m table,
        # a ball that does not fit its shooter lane. The simulator would build it anyway.
        for side, f in self.flippers.items():
            _check_bat(f"flippers.{side}", f, self.table)
        if 2 * self.ball.radius >= self.plunger.lane_width:
            raise ValueError(
                f"ball.radius {self.ball.radius:g} m: the ball must fit the shooter lane "
                f"(plunger.lane_width {self.plunger.lane_width:g} m, so a radius below "
                f"{self.plunger.lane_width / 2:g} m)"
            )
        return self

    @model_validator(mode="after")
    def _inside_cabinet(self) -> Playfield:
        # Everything the ball meets, starts from or is judged by lies on the playfield: a
        # target at (5, 5) m is accepted by the simulator and never hit; a drop point
        # outside fails only once a shot starts there.
        t, r = self.table, self.ball.radius
        for name, target in self.targets.items():
            _check_inside(f"targets.{name}.center", target.center, t)
            a = math.radians(target.facing_deg + 90)  # along the face
            half = target.width / 2
            for end in (-half, half):
                x, y = target.center[0] + end * math.cos(a), target.center[1] + end * math.sin(a)
                _check_inside(
                    f"an end of targets.{name}'s face (width {target.width:g} m)", (x, y), t
                )
        for i, b in enumerate(self.bumpers):
            _check_inside(f"bumpers[{i}] '{b.name}' (radius {b.radius:g} m)", b.center, t, b.radius)
        for ramp_name, ramp in self.ramps.items():
            for which, point in ramp.drop_points.items():
                _check_inside(f"ramps.{ramp_name}.drop_points.{which} (a ball)", point, t, r)
            for point in ramp.exit:
                _check_inside(f"ramps.{ramp_name}.exit", point, t)
            for i, w in enumerate(ramp.walls):
                for point in w.points:
                    _check_inside(f"ramps.{ramp_name}.walls[{i}] '{w.name}'", point, t)
        _check_inside("plunger.ball_rest (a ball)", self.plunger.ball_rest, t, r)
        for name, point in self.starts.items():
            _check_inside(f"starts.{name} (a ball)", point, t, r)
        for i, w in enumerate(self.walls):
            for point in w.points:
                # The cabinet's own walls lie on its edges, their centre lines half their
                # thickness outside.
                _check_inside(f"walls[{i}] '{w.name}'", point, t, -w.thickness / 2)
        for i, g in enumerate(self.gates):
            for point in g.points:
                _check_inside(f"gates[{i}] '{g.name}'", point, t)
        for i, sl in enumerate(self.slingshots):
            for point in sl.points:
                _check_inside(f"slingshots[{i}] '{sl.name}'", point, t)
        for side, polygon in self.control_region.items():
            for point in polygon:
                _check_inside(f"control_region.{side}", point, t)
        for i, f in enumerate(self.fiducials):
            _check_inside(f"fiducials[{i}] (id {f.id})", f.center, t, f.size / 2)
        lowest = min(f.pivot[1] for f in self.flippers.values())
        if not t.y_min <= self.drain.y < lowest:
            raise ValueError(
                f"drain.y {self.drain.y:g} m: the drain line lies in the cabinet (y from "
                f"{t.y_min:g} m) below the flipper pivots (y {lowest:g} m); elsewhere a ball "
                "is lost at once or never"
            )
        return self

    def _material_uses(self):
        for side, f in self.flippers.items():
            yield f"flippers.{side}", f.material
        for i, w in enumerate(self.walls):
            yield f"walls[{i}]", w.material
        for i, g in enumerate(self.gates):
            yield f"gates[{i}]", g.material
        for i, s in enumerate(self.slingshots):
            yield f"slingshots[{i}]", s.material
        for i, b in enumerate(self.bumpers):
            yield f"bumpers[{i}]", b.material
        for n, t in self.targets.items():
            yield f"targets.{n}", t.material
        for n, r in self.ramps.items():
            for i, w in enumerate(r.walls):
                yield f"ramps.{n}.walls[{i}]", w.material

    def element_names(self) -> list[str]:
        """Every named element that the ball can touch and the scoring rules can name."""
        names = [f"flipper_{s}" for s in self.flippers]
        names += [w.name for w in self.walls] + [g.name for g in self.gates]
        names += [w.name for r in self.ramps.values() for w in r.walls]
        names += [s.name for s in self.slingshots] + [b.name for b in self.bumpers]
        names += list(self.targets) + ["plunger", "drain"]
        return names

    def drop_point(self, ref: str) -> Point:
        """Position of a ramp drop point named like ``left.upper``."""
        ramp, _, which = ref.partition(".")
        try:
            return self.ramps[ramp].drop_points[which]  # type: ignore[index]
        except KeyError:
            allowed = [f"{r}.{d}" for r, rp in self.ramps.items() for d in rp.drop_points]
            raise KeyError(f"unknown drop point '{ref}'; {self.name} has {allowed}") from None


def _check_bat(key: str, f: Flipper, table: Table) -> None:
    """Refuse a bat that does not fit inside the cabinet, at rest or raised."""
    for angle in (f.rest_deg, f.up_deg):
        a = math.radians(angle)
        tip = (f.pivot[0] + f.length * math.cos(a), f.pivot[1] + f.length * math.sin(a))
        for (x, y), r in ((f.pivot, f.base_radius), (tip, f.tip_radius)):
            inside = (table.x_min + r <= x <= table.x_max - r) and (
                table.y_min + r <= y <= table.y_max - r
            )
            if not inside:
                raise ValueError(
                    f"{key}: the bat (length {f.length:g} m from its pivot {tuple(f.pivot)}) "
                    f"reaches ({x:.3f}, {y:.3f}) at {angle:g} deg, outside the cabinet "
                    f"(x {table.x_min:g}..{table.x_max:g}, y {table.y_min:g}..{table.y_max:g} m)"
                )


def _check_inside(what: str, point, table: Table, margin: float = 0.0) -> None:
    """Refuse a ``point`` (of an element ``margin`` m in radius) outside the cabinet."""
    x, y = point
    slack = 1e-9  # a point on the edge, written in rounded decimals, is on it
    inside = (table.x_min + margin - slack <= x <= table.x_max - margin + slack) and (
        table.y_min + margin - slack <= y <= table.y_max - margin + slack
    )
    if not inside:
        whole = " with all of it" if margin > 0 else ""
        raise ValueError(
            f"{what} at ({x:.4g}, {y:.4g}) m is not inside the cabinet{whole} (x "
            f"{table.x_min:g}..{table.x_max:g}, y {table.y_min:g}..{table.y_max:g} m): move it "
            "onto the playfield"
        )


def available_playfields() -> list[str]:
    """Names of the playfields shipped under ``playfields/``."""
    return sorted(p.stem for p in PLAYFIELD_DIR.glob("*.yaml"))


def load_playfield(name_or_path: str | Path) -> Playfield:
    """Load and validate a playfield by name (``default``) or by path to a YAML file."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = PLAYFIELD_DIR / f"{name_or_path}.yaml"
    from pipeline.params import DuplicateKeyError, check_regular_file, load_yaml

    if path.is_dir():
        raise PlayfieldError(f"{path}: is a folder, not a playfield file")
    try:
        check_regular_file(path, "playfield file")
    except ValueError as e:
        raise PlayfieldError(str(e)) from None
    if not path.is_file():
        raise PlayfieldError(
            f"{path}: no such playfield file; shipped playfields: {available_playfields()}"
        )
    try:
        raw = load_yaml(path.read_text())
    except UnicodeDecodeError:
        raise PlayfieldError(f"{path}: not a text file (a playfield is YAML)") from None
    except DuplicateKeyError as e:
        raise PlayfieldError(f"{path}: {e}") from None
    except yaml.YAMLError as e:
        raise PlayfieldError(f"{path}: not valid YAML: {str(e).splitlines()[0]}") from None
    if not isinstance(raw, dict):
        raise PlayfieldError(
            f"{path}: top level must be a mapping of keys, got {type(raw).__name__}"
        )
    raw["source"] = str(path)
    try:
        return Playfield.model_validate(raw)
    except ValidationError as e:
        raise PlayfieldError(_describe(path, e)) from None


def _describe(path: Path, err: ValidationError) -> str:
    from pipeline.params import problems, problems_line

    return problems_line(path, problems(Playfield, err, hidden=("source",)))
