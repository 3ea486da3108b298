"""Typed schemas of the raw dataset's JSON files, checked when they are read.

One pydantic model per file kind (docs/schemas.md lists them): :class:`CameraFile`
(``cameras/<stem>.json``), :class:`SequenceFile` (``sequence.json``) and :class:`SceneFile`
(``scene.json``). They are strict: a number where a name goes, a string where a number goes,
a mapping where a list goes (or the reverse), ``true`` for a number, NaN and infinities are
refused; the project's own records refuse unknown keys (``scene.json``'s top level, which
the renderer fills with the layout's metadata, takes any). Sizes are bounded
(:data:`MAX_IMAGE_SIDE`, :data:`MAX_EXTENT_M`) so that a file cannot ask for an image or a
map that exhausts memory.

:func:`validate` checks a parsed document against a model and raises the caller's error type
with one line: the file, the field's path (pydantic's ``loc``, e.g. ``K[1][1]``), what is
wrong, and the fix.
"""

from __future__ import annotations

from typing import Annotated, Any, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

# The largest image side (px) a camera file may give: 16k, far above any depth camera's.
MAX_IMAGE_SIDE = 16384
# The farthest (m) from the world origin a pose, path or person may be: 10 km.
MAX_EXTENT_M = 1.0e4
# Tolerances of a rigid pose: |det R - 1| and max |R^T R - I|, and of the constant rows.
RIGID_TOL = 1e-3

_STRICT = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True)

Finite = float  # finite by the models' config (allow_inf_nan=False)
Coord = Annotated[float, Field(ge=-MAX_EXTENT_M, le=MAX_EXTENT_M)]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Name = Annotated[str, Field(min_length=1, max_length=1000)]
Row3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Row4 = Annotated[list[Finite], Field(min_length=4, max_length=4)]
Matrix3 = Annotated[list[Row3], Field(min_length=3, max_length=3)]
Matrix4 = Annotated[list[Row4], Field(min_length=4, max_length=4)]
Point2 = Annotated[list[Coord], Field(min_length=2, max_length=2)]
Point3 = Annotated[list[Coord], Field(min_length=3, max_length=3)]
Vector3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Side = Annotated[int, Field(gt=0, le=MAX_IMAGE_SIDE)]
Count = Annotated[int, Field(ge=0)]


def check_intrinsics(K) -> str | None:
    """What is wrong with a 3x3 pinhole ``K`` (pixels), or None: fx, fy > 0, last row
    0 0 1, finite and non-singular."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        return "must be 3x3 finite numbers"
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        return f"needs fx = K[0][0] > 0 and fy = K[1][1] > 0, got {K[0, 0]}, {K[1, 1]}"
    if not np.allclose(K[2], (0.0, 0.0, 1.0), atol=RIGID_TOL, rtol=0):
        return f"last row must be [0, 0, 1], got {K[2].tolist()}"
    if not abs(np.linalg.det(K)) > 1e-12 * K[0, 0] * K[1, 1]:
        return "is singular (det K = 0)"
    return None


def check_rigid(T) -> str | None:
    """What is wrong with a 4x4 pose (camera-to-world), or None: last row 0 0 0 1, a
    rotation (orthonormal, det 1) within :data:`RIGID_TOL`, a translation within
    :data:`MAX_EXTENT_M`."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return "must be 4x4 finite numbers"
    if not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0), atol=RIGID_TOL, rtol=0):
        return f"last row must be [0, 0, 0, 1], got {T[3].tolist()}"
    R = T[:3, :3]
    if abs(np.linalg.det(R) - 1.0) > RIGID_TOL or \
            np.abs(R.T @ R - np.eye(3)).max() > RIGID_TOL:
        return "top-left 3x3 must be a rotation (orthonormal, det 1)"
    if np.abs(T[:3, 3]).max() > MAX_EXTENT_M:
        return f"translation {T[:3, 3].tolist()} is beyond {MAX_EXTENT_M:g} m"
    return None


class _Invalid(ValueError):
    """A model validator's complaint about one field (``loc``)."""

    def __init__(self, loc: tuple, msg: str):
        super().__init__(msg)
        self.loc, self.msg = loc, msg


# ---------------------------------------------------------------------------- cameras/<stem>.json

class RobotRecord(BaseModel):
    """The robot's pose: x, y (m), yaw (rad)."""

    model_config = _STRICT
    x: Coord
    y: Coord
    yaw: Finite


class CameraFile(BaseModel):
    """``cameras/<stem>.json``: image size (px), pinhole ``K`` and the camera-to-world pose
    ``world_from_camera`` (OpenCV axes), plus the renderer's record of how it drew the pose."""

    model_config = _STRICT
    width: Side
    height: Side
    K: Matrix3
    world_from_camera: Matrix4
    # What riskmap.render.dataset adds (riskmap.render.cameras.camera_record's extras).
    layout: Count | None = None
    vertex: Count | None = None
    frame: Count | None = None
    t: NonNegative | None = None
    position: Point3 | None = None
    yaw_deg: Finite | None = None
    pitch_deg: Finite | None = None
    roll_deg: Finite | None = None
    attempts: Count | None = None
    visible_objects: Count | None = None
    coverage: Annotated[float, Field(ge=0, le=1)] | None = None
    robot: RobotRecord | None = None

    @model_validator(mode="after")
    def _camera(self):
        for key, problem in (("K", check_intrinsics(self.K)),
                             ("world_from_camera", check_rigid(self.world_from_camera))):
            if problem:
                raise _Invalid((key,), problem)
        return self


# ---------------------------------------------------------------------------- sequence.json

class SequenceFrame(BaseModel):
    """One frame of ``sequence.json``."""

    model_config = _STRICT
    stem: Name
    t: Annotated[float, Field(ge=0)]
    robot: RobotRecord
    frame: Count | None = None
    distance_m: NonNegative | None = None
    camera_file: Name | None = None
    world_from_camera: Matrix4 | None = None

    @model_validator(mode="after")
    def _pose(self):
        if self.world_from_camera is not None:
            problem = check_rigid(self.world_from_camera)
            if problem:
                raise _Invalid(("world_from_camera",), problem)
        return self


class CameraMount(BaseModel):
    model_config = _STRICT
    height_m: Finite
    pitch_deg: Finite
    roll_deg: Finite


class PathRecord(BaseModel):
    """The robot's path: waypoints and dense samples every ``spacing_m`` (m)."""

    model_config = _STRICT
    length_m: NonNegative | None = None
    waypoints: list[Point2] | None = None
    spacing_m: Positive | None = None
    samples_xy: list[Point2] | None = None


class SequenceFile(BaseModel):
    """``sequence.json``: frame rate, the frames in time order, and the drive's record."""

    model_config = _STRICT
    fps: Positive
    frames: list[SequenceFrame]
    num_frames: Count | None = None
    layout: Count | None = None
    seed: int | None = None
    robot_speed_mps: NonNegative | None = None
    duration_s: NonNegative | None = None
    camera: CameraMount | None = None
    path: PathRecord | None = None
    people_in_view_6m: Annotated[float, Field(ge=0, le=1)] | None = None
    scenario: Name | None = None
    scenario_params: dict[str, Any] | None = None
    drive: dict[str, Any] | None = None  # the scenario drive's geometry

    @model_validator(mode="after")
    def _order(self):
        if self.num_frames is not None and self.num_frames != len(self.frames):
            raise _Invalid(("num_frames",), f"says {self.num_frames} but 'frames' lists "
                                            f"{len(self.frames)}")
        return self


# ---------------------------------------------------------------------------- scene.json

class InstanceRecord(BaseModel):
    """One annotated object: its individual category (Table 1, or the distractors') and
    Blender object (the renderer always writes it; hand-made files may leave it out)."""

    model_config = _STRICT
    category: Name
    object: Name | None = None


class PersonState(BaseModel):
    model_config = _STRICT
    position: Point3
    velocity: Vector3
    yaw: Finite
    t: NonNegative | None = None


class Trajectory(BaseModel):
    model_config = _STRICT
    t: list[NonNegative]
    xy: list[Point2]


class PersonRecord(BaseModel):
    """A walking person of a sequence: object, walk (or scenario role and keyframes) and its
    state per frame stem."""

    model_config = _STRICT
    object: Name
    frames: dict[str, PersonState]
    speed_mps: NonNegative | None = None
    heading_rad: Finite | None = None
    role: Name | None = None
    facing_rad: Finite | None = None
    trajectory: Trajectory | None = None


PassIndex = Annotated[str, Field(pattern=r"^[0-9]{1,9}$")]


class SceneFile(BaseModel):
    """``scene.json``: pass index -> instance, and for sequences pass index -> person; any
    other top-level key is the layout's metadata."""

    model_config = ConfigDict(strict=True, extra="allow", allow_inf_nan=False, frozen=True)
    instances: dict[PassIndex, InstanceRecord]
    people: dict[PassIndex, PersonRecord] | None = None


# ---------------------------------------------------------------------------- checking

M = TypeVar("M", bound=BaseModel)


def field_path(loc: tuple) -> str:
    """pydantic's ``loc`` as a path: ``("K", 1, 1)`` -> ``K[1][1]``, ``("instances", "3",
    "category")`` -> ``instances.3.category``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or "(top level)"


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def problem(model: type[M], data) -> tuple[M | None, str | None]:
    """(the document as ``model``, None), or (None, ``'<field>: <what is wrong>'``) for its
    first fault."""
    try:
        return model.model_validate(data), None
    except _Invalid as e:
        return None, f"{field_path(e.loc)}: {e.msg}"
    except ValidationError as e:
        err = e.errors(include_url=False)[0]
        loc = tuple(err.get("loc", ()))
        ctx_err = (err.get("ctx") or {}).get("error")
        if isinstance(ctx_err, _Invalid):
            return None, f"{field_path(loc + ctx_err.loc)}: {ctx_err.msg}"
        msg = err["msg"]
        if loc and loc[-1] == "[key]":  # a mapping's key, e.g. a pass index that is no number
            return None, (f"{field_path(loc[:-1])}: bad key ({msg[0].lower() + msg[1:]}; a "
                          "pass index is a whole number)")
        if err["type"] == "missing":
            return None, f"{field_path(loc)}: missing"
        if err["type"] == "extra_forbidden":
            return None, f"{field_path(loc)}: unknown key"
        return None, f"{field_path(loc)}: {msg[0].lower() + msg[1:]} (got {_short(err['input'])})"


def validate(model: type[M], data, where, error: type[Exception], fix: str) -> M:
    """``data`` (a parsed JSON document of file ``where``) as ``model``, or ``error`` with
    one line: ``<where>: <field>: <what is wrong>; <fix>``."""
    doc, why = problem(model, data)
    if why is not None:
        raise error(f"{where}: {why}; {fix}")
    return doc
