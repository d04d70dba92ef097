"""Foxglove messages for viewing a swarm run (DESIGN §6): pure builders, no I/O.

Every function here turns numpy arrays into Foxglove well-known protobuf messages
(``foxglove_schemas_protobuf``); the :class:`cosim.log.recorder.Recorder` writes them. Geometry
is in the local ENU frame ``"world"``: x east, y north, z up (height above ground), metres.
Times are integer simulation nanoseconds.

Scene entities carry a lifetime of 0 (they persist until replaced) and keep the same ids from one
update to the next, so Foxglove replaces them in place:

- ``chute_03``: the canopy (a flat cylinder coloured by phase) and its label;
- ``chute_03/trail``: the path flown so far (LINE_STRIP);
- ``target``: a flat red disc with a cross on the ground;
- ``links``: the communication graph (LINE_LIST, one segment per link);
- ``centroid/track``: the swarm's true centroid over the last ``[record] trail_s``
  (LINE_STRIP, :func:`line_entity_bytes`) and ``centroid/desired``: a small 3-D cross at the
  guidance's desired centroid (:func:`cross_entity_bytes`); the recorder passes both to
  :func:`scene_update_bytes` as extra entities.

Inputs are checked at the boundary: wrong shapes and NaN/inf are ``ValueError`` naming the
argument, so a non-finite number never reaches a log as data.

The messages logged at every step (scene, transforms, location fixes) are built directly in
the protobuf wire format, ten to twenty times faster than filling the messages field by field:
``*_bytes`` functions return the serialised message, which the recorder logs as it is
(:meth:`cosim.log.recorder.Recorder.write_proto_bytes`); the message builders parse that same
encoding, so both give the same message. The wire format allows it simply: a field is a key
(field number and wire type, taken from the message descriptors) and a value (a varint, 8 bytes
of a double, or a length and bytes); and the concatenated encodings of one message type decode
as the merged message, so the constant parts (colours, sizes, flags) are serialised once with
the protobuf library and only the numbers that change are packed (``struct``, numpy).
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Iterable, Sequence
from typing import NamedTuple

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message
from google.protobuf.timestamp_pb2 import Timestamp
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FRAME_ID",
    "SCENE_TOPIC",
    "TRANSFORMS_TOPIC",
    "EVENTS_TOPIC",
    "PHASE_FREE_FALL",
    "PHASE_OPENING",
    "PHASE_OPEN",
    "PHASE_LANDED",
    "PHASE_NAMES",
    "PHASE_COLORS",
    "TARGET_COLOR",
    "LINK_COLOR",
    "LOG_LEVELS",
    "RGBA",
    "agent_name",
    "agent_topic",
    "timestamp",
    "scene_update",
    "scene_update_bytes",
    "polygon_entity",
    "ellipse_entity",
    "line_entity",
    "line_entity_bytes",
    "cross_entity_bytes",
    "CENTROID_TRACK_ID",
    "DESIRED_CENTROID_ID",
    "CENTROID_COLOR",
    "DESIRED_CENTROID_COLOR",
    "frame_transforms",
    "frame_transforms_bytes",
    "location_fix",
    "location_fixes_bytes",
    "log_message",
]

#: Foxglove frame of all scene geometry: local ENU, metres
FRAME_ID = "world"

#: topics of the swarm-wide Foxglove messages (the shipped layout refers to them)
SCENE_TOPIC = "/swarm/scene"
TRANSFORMS_TOPIC = "/tf"
EVENTS_TOPIC = "/events"

#: plant ``phase`` output (DESIGN §3)
PHASE_FREE_FALL = 0
PHASE_OPENING = 1
PHASE_OPEN = 2
PHASE_LANDED = 3
PHASE_NAMES: tuple[str, ...] = ("free fall", "opening", "open", "landed")

#: colour as (r, g, b, a), each in [0, 1]
RGBA = tuple[float, float, float, float]

#: canopy colour by phase, indexed by the phase code: grey, orange, blue, green
PHASE_COLORS: tuple[RGBA, ...] = (
    (0.55, 0.55, 0.55, 1.0),
    (1.0, 0.55, 0.0, 1.0),
    (0.12, 0.45, 0.95, 1.0),
    (0.15, 0.75, 0.25, 1.0),
)
TARGET_COLOR: RGBA = (0.9, 0.1, 0.1, 1.0)
LINK_COLOR: RGBA = (0.95, 0.95, 0.3, 0.6)
CENTROID_COLOR: RGBA = (1.0, 1.0, 1.0, 0.9)
DESIRED_CENTROID_COLOR: RGBA = (0.1, 0.9, 0.9, 1.0)
_LABEL_COLOR: RGBA = (1.0, 1.0, 1.0, 1.0)
_TRAIL_ALPHA = 0.7

#: scene entities of the swarm centroid (drawn by cosim.log.recording)
CENTROID_TRACK_ID = "centroid/track"
DESIRED_CENTROID_ID = "centroid/desired"

#: foxglove.Log levels accepted by :func:`log_message`
LOG_LEVELS: tuple[str, ...] = ("DEBUG", "INFO", "WARNING", "ERROR", "FATAL")

#: line thickness in screen pixels (lines are scale-invariant: the scene spans kilometres)
_LINE_PX = 2.0

# WGS-84 ellipsoid
_WGS84_A_M = 6378137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)

_NS_PER_S = 1_000_000_000


# --------------------------------------------------------------------------- protobuf wire format


def _varint(value: int) -> bytes:
    """Base-128 varint of a non-negative integer."""
    if value < 0x80:
        return bytes((value,))
    if value < 0x4000:
        return bytes((value & 0x7F | 0x80, value >> 7))
    out = bytearray()
    while value >= 0x80:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


_FIXED64_TYPES = {FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FIXED64}
_LEN_TYPES = {FieldDescriptor.TYPE_MESSAGE, FieldDescriptor.TYPE_STRING, FieldDescriptor.TYPE_BYTES}


def _key(message_type: type[Message], field: str) -> bytes:
    """Key of ``field`` in the wire format: its number and wire type, from the descriptor."""
    fd = message_type.DESCRIPTOR.fields_by_name[field]
    if fd.type in _FIXED64_TYPES and not fd.is_packed:
        wire_type = 1
    elif fd.type in _LEN_TYPES or fd.is_packed:
        wire_type = 2
    else:
        raise TypeError(
            f"{message_type.DESCRIPTOR.full_name}.{field}: not a wire-format field here"
        )
    return _varint(fd.number << 3 | wire_type)


def _len(key: bytes, payload: bytes) -> bytes:
    """A length-delimited field: sub-message, string or packed repeated."""
    return key + _varint(len(payload)) + payload


def _one_byte_keys(message_type: type[Message], fields: str) -> tuple[int, ...]:
    keys = tuple(_key(message_type, f) for f in fields)
    if any(len(k) != 1 for k in keys):
        raise RuntimeError(f"{message_type.DESCRIPTOR.full_name}: keys of {fields} are not 1 byte")
    return tuple(k[0] for k in keys)


# Vector3 and Point3 are (x, y, z) doubles; Quaternion (x, y, z, w): one key byte before each
_XYZ_KEYS = _one_byte_keys(Vector3, "xyz")
if _one_byte_keys(Point3, "xyz") != _XYZ_KEYS:
    raise RuntimeError("foxglove.Point3 and foxglove.Vector3 no longer share their wire format")
_XYZW_KEYS = _one_byte_keys(Quaternion, "xyzw")
_XYZ = struct.Struct("<BdBdBd")
_XYZW = struct.Struct("<BdBdBdBd")
_POINTS_KEY = _key(LinePrimitive, "points")
# one LinePrimitive.points entry: key, length (27), then x, y, z with their keys
_POINT_DTYPE = np.dtype(
    [
        ("key", "u1"),
        ("size", "u1"),
        ("kx", "u1"),
        ("x", "<f8"),
        ("ky", "u1"),
        ("y", "<f8"),
        ("kz", "u1"),
        ("z", "<f8"),
    ]  # fmt: skip
)
if len(_POINTS_KEY) != 1 or _POINT_DTYPE.itemsize != 2 + _XYZ.size:
    raise RuntimeError("foxglove.LinePrimitive.points no longer has the expected wire format")
_POINT_TEMPLATE = np.array(
    (_POINTS_KEY[0], _XYZ.size, _XYZ_KEYS[0], 0.0, _XYZ_KEYS[1], 0.0, _XYZ_KEYS[2], 0.0),
    dtype=_POINT_DTYPE,
)

_U_ENTITIES = _key(SceneUpdate, "entities")
_E_TIMESTAMP = _key(SceneEntity, "timestamp")
_E_FRAME_ID = _key(SceneEntity, "frame_id")
_E_ID = _key(SceneEntity, "id")
_E_LIFETIME = _key(SceneEntity, "lifetime")
_E_METADATA = _key(SceneEntity, "metadata")
_E_CYLINDERS = _key(SceneEntity, "cylinders")
_E_LINES = _key(SceneEntity, "lines")
_E_TEXTS = _key(SceneEntity, "texts")
_POSE_POSITION = _key(Pose, "position")
_CYLINDER_POSE = _key(CylinderPrimitive, "pose")
_CYLINDER_COLOR = _key(CylinderPrimitive, "color")
_TEXT_POSE = _key(TextPrimitive, "pose")
_TEXT_COLOR = _key(TextPrimitive, "color")
_TEXT_TEXT = _key(TextPrimitive, "text")
_LINE_COLOR = _key(LinePrimitive, "color")
_TRANSFORMS = _key(FrameTransforms, "transforms")
_TF_TIMESTAMP = _key(FrameTransform, "timestamp")
_TF_PARENT = _key(FrameTransform, "parent_frame_id")
_TF_CHILD = _key(FrameTransform, "child_frame_id")
_TF_TRANSLATION = _key(FrameTransform, "translation")
_TF_ROTATION = _key(FrameTransform, "rotation")
# FrameTransform translation (a Vector3) and rotation (a Quaternion): key and length
_TF_TRANSLATION_PREFIX = _TF_TRANSLATION + _varint(_XYZ.size)
_TF_ROTATION_PREFIX = _TF_ROTATION + _varint(_XYZW.size)
_FIX_TIMESTAMP = _key(LocationFix, "timestamp")
_FIX_FRAME_ID = _key(LocationFix, "frame_id")
_FIX_LLA = _one_byte_keys(LocationFix, ("latitude", "longitude", "altitude"))
_FIX_COVARIANCE = _key(LocationFix, "position_covariance")
_COVARIANCE = struct.Struct("<9d")
_LINE_STRIP = LinePrimitive.Type.LINE_STRIP
_LINE_LIST = LinePrimitive.Type.LINE_LIST
# proto3 zero-fills a Quaternion (w = 0), so the identity must be spelled out
_IDENTITY_POSE_TAIL = Pose(orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)).SerializeToString()
_ORIGIN_POSE = Pose(
    position=Vector3(x=0.0, y=0.0, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
)


def _xyz(x: float, y: float, z: float) -> bytes:
    """A Vector3 or Point3."""
    return _XYZ.pack(_XYZ_KEYS[0], x, _XYZ_KEYS[1], y, _XYZ_KEYS[2], z)


def _xyzw(x: float, y: float, z: float, w: float) -> bytes:
    """A Quaternion."""
    kx, ky, kz, kw = _XYZW_KEYS
    return _XYZW.pack(kx, x, ky, y, kz, z, kw, w)


def _pose_bytes(x: float, y: float, z: float) -> bytes:
    """A Pose at (x, y, z) with the identity orientation."""
    return _len(_POSE_POSITION, _xyz(x, y, z)) + _IDENTITY_POSE_TAIL


def _pose_slot(key: bytes, pose_key: bytes, tail: bytes) -> tuple[bytes, bytes]:
    """The field ``key`` holding a primitive posed at a point, cut around the point.

    ``prefix + _xyz(x, y, z) + suffix`` is the field of a primitive whose pose (field
    ``pose_key``) is at (x, y, z) with the identity orientation, and whose other fields are
    ``tail``: the point's 27 bytes come just before the orientation and ``tail``.
    """
    field = _len(key, _len(pose_key, _pose_bytes(0.0, 0.0, 0.0)) + tail)
    end = len(field) - len(tail) - len(_IDENTITY_POSE_TAIL)
    return field[: end - _XYZ.size], field[end:]


def _points_bytes(points: NDArray[np.float64]) -> bytes:
    """The ``points`` field of a LinePrimitive through ``points`` (K, 3): one entry per row."""
    if not len(points):
        return b""
    rec = np.empty(len(points), _POINT_DTYPE)
    rec[...] = _POINT_TEMPLATE  # the keys and the length
    rec["x"], rec["y"], rec["z"] = points.T
    return rec.tobytes()


# --------------------------------------------------------------------------- names and time


def agent_name(i: int, n: int | None = None) -> str:
    """Name of agent ``i`` (0-based) of a swarm of ``n``: ``agent_name(3) == "chute_03"``,
    zero-padded to the width of the largest index (at least two digits), so that the names
    sort in order: ``agent_name(7, 1000) == "chute_007"``.

    The name is the agent's topic prefix, scene-entity id and transform frame id.
    """
    if type(i) is not int or i < 0:
        if isinstance(i, bool) or not isinstance(i, int | np.integer) or i < 0:
            raise ValueError(f"agent index must be a non-negative integer, got {i!r}")
        i = int(i)
    width = 2 if n is None or n <= 100 else len(str(int(n) - 1))
    return f"chute_{i:0{width}d}"


def agent_topic(i: int, signal: str, n: int | None = None) -> str:
    """Per-agent topic ``/chute_03/<signal>`` (DESIGN §6) of agent ``i`` of ``n``."""
    if not signal or signal.startswith("/"):
        raise ValueError(f"signal must be a non-empty relative name, got {signal!r}")
    return f"/{agent_name(i, n)}/{signal}"


def timestamp(t_ns: int) -> Timestamp:
    """``google.protobuf.Timestamp`` of a simulation time.

    Parameters
    ----------
    t_ns : int
        Simulation time, integer nanoseconds >= 0 (no float round trip).
    """
    if isinstance(t_ns, bool) or not isinstance(t_ns, int | np.integer) or t_ns < 0:
        raise ValueError(f"t_ns must be a non-negative integer of nanoseconds, got {t_ns!r}")
    seconds, nanos = divmod(int(t_ns), _NS_PER_S)
    return Timestamp(seconds=seconds, nanos=nanos)


# --------------------------------------------------------------------------- checks and pieces


def _array(name: str, value: ArrayLike, shape: tuple[int | None, ...]) -> NDArray[np.float64]:
    """``value`` as a float array of ``shape`` (None = any length), finite, else ValueError."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != len(shape) or any(
        want is not None and have != want for have, want in zip(arr.shape, shape, strict=True)
    ):
        want_txt = "(" + ", ".join("K" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want_txt}, got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = tuple(int(k) for k in np.argwhere(~np.isfinite(arr))[0])
        raise ValueError(f"{name} has a non-finite value at index {bad}: {arr[bad]}")
    return arr


def _scalar(name: str, value: float) -> float:
    """``value`` as a finite float, else ValueError (cheap for a Python number)."""
    if type(value) is float or type(value) is int:
        if math.isfinite(value):
            return float(value)
        raise ValueError(f"{name} has a non-finite value at index (): {value}")
    return float(_array(name, value, ()))


def _color_bytes(rgba: RGBA | Sequence[float]) -> bytes:
    """Serialised Color of ``rgba``; ValueError outside [0, 1] (cached per colour)."""
    try:
        key = tuple(float(c) for c in rgba)
    except (TypeError, ValueError):
        key = tuple(_array("color", rgba, (4,)).tolist())  # raises with the shape or value
    return _checked_color_bytes(key)


@functools.lru_cache(maxsize=256)
def _checked_color_bytes(rgba: tuple[float, ...]) -> bytes:
    c = _array("color", rgba, (4,))
    if np.any(c < 0.0) or np.any(c > 1.0):
        raise ValueError(f"color components must lie in [0, 1], got {tuple(c)}")
    return Color(r=c[0], g=c[1], b=c[2], a=c[3]).SerializeToString()


def _yaw_quaternion(yaw_rad: float) -> tuple[float, float, float, float]:
    """Rotation by ``yaw_rad`` about +z (counter-clockwise seen from above): (x, y, z, w)."""
    half = 0.5 * float(yaw_rad)
    return 0.0, 0.0, math.sin(half), math.cos(half)


def _entity_head(t_ns: int) -> bytes:
    """Fields shared by the entities of one update: timestamp, frame ``world``, lifetime 0."""
    stamp = timestamp(t_ns).SerializeToString()
    return _len(_E_TIMESTAMP, stamp) + _len(_E_FRAME_ID, FRAME_ID.encode()) + _len(_E_LIFETIME, b"")


def _entity_bytes(head: bytes, entity_id: str, body: bytes) -> bytes:
    """A SceneEntity that persists until replaced (lifetime 0); ``body``: its primitives."""
    return head + _len(_E_ID, entity_id.encode()) + body


def _line_bytes(points: bytes, color: bytes, kind: int) -> bytes:
    """The ``lines`` field of an entity: a LinePrimitive in world coordinates.

    ``points`` from :func:`_points_bytes`, ``color`` from :func:`_color_bytes`.
    """
    return _len(_E_LINES, _line_head(kind) + _len(_LINE_COLOR, color) + points)


@functools.lru_cache(maxsize=8)
def _line_head(kind: int) -> bytes:
    line = LinePrimitive(type=kind, pose=_ORIGIN_POSE, thickness=_LINE_PX, scale_invariant=True)
    return line.SerializeToString()


def _line_entity_bytes(
    entity_id: str, t_ns: int, points: NDArray[np.float64], color: RGBA, kind: int
) -> bytes:
    body = _line_bytes(_points_bytes(points), _color_bytes(color), kind)
    return _entity_bytes(_entity_head(t_ns), entity_id, body)


def line_entity_bytes(entity_id: str, t_ns: int, points: ArrayLike, color: RGBA) -> bytes:
    """:func:`line_entity` serialised (a LINE_STRIP entity), for ``extra_entity_bytes``."""
    pts = _array(f"{entity_id}: points", points, (None, 3))
    return _line_entity_bytes(entity_id, t_ns, pts, color, _LINE_STRIP)


def cross_entity_bytes(entity_id: str, t_ns: int, center: ArrayLike | None, half_size_m: float,
                       color: RGBA) -> bytes:  # fmt: skip
    """A 3-D cross (LINE_LIST: three segments of ``2 half_size_m`` along x, y and z through
    ``center`` (3,), m), serialised, for ``extra_entity_bytes``; ``center`` None: the entity
    without primitives (it replaces, so hides, the previous cross of the same id)."""
    if center is None:
        return _entity_bytes(_entity_head(t_ns), entity_id, b"")
    x, y, z = _array(f"{entity_id}: center", center, (3,)).tolist()
    h = _scalar(f"{entity_id}: half_size_m", half_size_m)
    pts = np.array([[x - h, y, z], [x + h, y, z], [x, y - h, z], [x, y + h, z],
                    [x, y, z - h], [x, y, z + h]])  # fmt: skip
    return _line_entity_bytes(entity_id, t_ns, pts, color, _LINE_LIST)


def ellipse_rings(centers: ArrayLike, covs: ArrayLike, kappa: float,
                  n_points: int = 32) -> NDArray[np.float64]:  # fmt: skip
    """Closed horizontal ``kappa``-sigma contours of N covariances, vectorized.

    Parameters
    ----------
    centers : (N, 3) m; covs : (N, 2, 2) m^2 (symmetric positive semi-definite)

    Returns
    -------
    (N, n_points + 1, 3) the contour points at each centre's height (last = first), m.
    """
    c = np.asarray(centers, dtype=float).reshape(-1, 3)
    cov = np.asarray(covs, dtype=float).reshape(-1, 2, 2)
    eigval, eigvec = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, 1, 2)))
    theta = np.linspace(0.0, 2.0 * np.pi, n_points + 1)
    theta[-1] = 0.0
    unit = np.stack([np.cos(theta), np.sin(theta)])  # (2, n + 1)
    scaled = np.sqrt(np.clip(eigval, 0.0, None))[:, :, None] * unit  # (N, 2, n + 1)
    offsets = kappa * np.einsum("nij,njk->nki", eigvec, scaled)  # (N, n + 1, 2)
    z = np.broadcast_to(c[:, None, 2:3], (len(c), n_points + 1, 1))
    return np.concatenate([offsets + c[:, None, :2], z], axis=2)


def _phase_color(phase: int) -> RGBA:
    if not 0 <= phase < len(PHASE_COLORS):
        raise ValueError(f"phase must be one of 0..{len(PHASE_COLORS) - 1}, got {phase}")
    return PHASE_COLORS[phase]


# --------------------------------------------------------------------------- entity builders


def line_entity(entity_id: str, points: ArrayLike, color: RGBA, *, t_ns: int = 0) -> SceneEntity:
    """Entity holding one open polyline (LINE_STRIP).

    Parameters
    ----------
    entity_id : str
        Stable entity id (reuse it to replace the previous line).
    points : array_like, shape (K, 3)
        Vertices in ``world``, m.
    color : RGBA
        Line colour.
    t_ns : int, optional
        Entity timestamp (simulation ns); :func:`scene_update` restamps extra entities.
    """
    pts = _array(f"{entity_id}: points", points, (None, 3))
    return SceneEntity.FromString(_line_entity_bytes(entity_id, t_ns, pts, color, _LINE_STRIP))


def polygon_entity(
    entity_id: str, xy: ArrayLike, z: float, color: RGBA, *, t_ns: int = 0
) -> SceneEntity:
    """Entity holding a closed polygon outline at height ``z`` (e.g. a Voronoi cell).

    The outline is a LINE_STRIP whose last vertex repeats the first.

    Parameters
    ----------
    entity_id : str
        Stable entity id.
    xy : array_like, shape (K, 2)
        Polygon vertices (east, north), m, in order; not repeated at the end.
    z : float
        Height of the outline, m.
    color : RGBA
        Line colour.
    t_ns : int, optional
        Entity timestamp (simulation ns).
    """
    verts = _array(f"{entity_id}: xy", xy, (None, 2))
    height = _array(f"{entity_id}: z", z, ())
    closed = np.vstack([verts, verts[:1]]) if len(verts) else verts
    pts = np.column_stack([closed, np.full(len(closed), height)])
    return SceneEntity.FromString(_line_entity_bytes(entity_id, t_ns, pts, color, _LINE_STRIP))


def ellipse_entity(
    entity_id: str,
    center: ArrayLike,
    cov: ArrayLike,
    kappa: float,
    color: RGBA = (1.0, 1.0, 1.0, 0.8),
    *,
    n_points: int = 64,
    t_ns: int = 0,
) -> SceneEntity:
    """Entity holding the horizontal ``kappa``-sigma ellipse of a 2-D covariance.

    The contour is ``{c + x : x^T C^-1 x = kappa^2}``, drawn through ``x = kappa V sqrt(L) u(θ)``
    with ``C = V diag(L) V^T`` and ``u(θ) = (cos θ, sin θ)`` at ``n_points`` angles, closed (the
    last point repeats the first), at height ``center[2]``.

    Parameters
    ----------
    entity_id : str
        Stable entity id.
    center : array_like, shape (3,)
        Ellipse centre in ``world``, m.
    cov : array_like, shape (2, 2)
        Symmetric positive semi-definite horizontal covariance, m^2.
    kappa : float, optional
        Contour in standard deviations (3 -> the 3-sigma ellipse).
    color : RGBA, optional
        Line colour.
    n_points : int, optional
        Number of distinct contour points (>= 3).
    t_ns : int, optional
        Entity timestamp (simulation ns).
    """
    c = _array(f"{entity_id}: center", center, (3,))
    cmat = _array(f"{entity_id}: cov", cov, (2, 2))
    k = float(_array(f"{entity_id}: kappa", kappa, ()))
    if k <= 0.0:
        raise ValueError(f"{entity_id}: kappa must be > 0, got {k}")
    if n_points < 3:
        raise ValueError(f"{entity_id}: n_points must be >= 3, got {n_points}")
    scale = max(1.0, float(np.max(np.abs(cmat))))
    if abs(cmat[0, 1] - cmat[1, 0]) > 1e-9 * scale:
        raise ValueError(f"{entity_id}: cov must be symmetric, got {cmat.tolist()}")
    eigval, eigvec = np.linalg.eigh(0.5 * (cmat + cmat.T))
    if eigval[0] < -1e-12 * scale:
        raise ValueError(f"{entity_id}: cov must be positive semi-definite, eigenvalues {eigval}")
    theta = np.linspace(0.0, 2.0 * np.pi, n_points, endpoint=False)
    unit = np.vstack([np.cos(theta), np.sin(theta)])  # (2, n)
    offsets = (k * eigvec @ (np.sqrt(np.clip(eigval, 0.0, None))[:, None] * unit)).T  # (n, 2)
    ring = np.vstack([offsets, offsets[:1]]) + c[:2]
    pts = np.column_stack([ring, np.full(len(ring), c[2])])
    return SceneEntity.FromString(_line_entity_bytes(entity_id, t_ns, pts, color, _LINE_STRIP))


# --------------------------------------------------------------------------- the swarm scene


def scene_update(
    t_ns: int,
    positions: ArrayLike,
    phases: ArrayLike,
    trails: Sequence[ArrayLike],
    target_xy: ArrayLike,
    links: ArrayLike,
    extra_entities: Iterable[SceneEntity] = (),
    *,
    canopy_radius_m: float = 5.0,
    canopy_height_m: float = 1.0,
    target_radius_m: float = 10.0,
    ground_z_m: float = 0.0,
) -> SceneUpdate:
    """The swarm's 3-D scene at ``t_ns``: canopies, labels, trails, target and links.

    Parameters
    ----------
    t_ns : int
        Simulation time, ns.
    positions : array_like, shape (N, 3)
        Agent positions in ``world`` (ENU), m.
    phases : array_like of int, shape (N,)
        Plant phase per agent (0 free fall, 1 opening, 2 open, 3 landed); sets the colour.
    trails : sequence of N array_like, each shape (K_i, 3)
        Path flown so far per agent, m (K_i may be 0); an array of shape (N, K, 3) is cheapest.
    target_xy : array_like, shape (2,)
        Landing target (east, north), m, drawn on the ground at ``ground_z_m``.
    links : array_like of int, shape (E, 2)
        Communication links as pairs of agent indices; one segment each.
    extra_entities : iterable of SceneEntity, optional
        More entities (cells, ellipses, ...); copied and stamped with ``t_ns``.
    canopy_radius_m, canopy_height_m : float, optional
        Canopy cylinder size, m.
    target_radius_m : float, optional
        Radius of the target disc, m.
    ground_z_m : float, optional
        Height of the ground, m.

    Returns
    -------
    SceneUpdate
        Entities ``chute_XX`` and ``chute_XX/trail`` per agent, then ``target``, ``links`` and
        the extra entities, all with frame ``world``, timestamp ``t_ns`` and lifetime 0. The
        same message as :func:`scene_update_bytes` encodes.
    """
    return SceneUpdate.FromString(
        scene_update_bytes(
            t_ns,
            positions,
            phases,
            trails,
            target_xy,
            links,
            extra_entities,
            canopy_radius_m=canopy_radius_m,
            canopy_height_m=canopy_height_m,
            target_radius_m=target_radius_m,
            ground_z_m=ground_z_m,
        )
    )


def _trail_points(trails: Sequence[ArrayLike], n: int) -> tuple[NDArray[np.float64], list[int]]:
    """All trail points (sum K_i, 3), checked, and the number of points per trail."""
    if len(trails) != n:
        raise ValueError(f"trails must hold one (K, 3) array per agent ({n}), got {len(trails)}")
    if isinstance(trails, np.ndarray) and trails.ndim == 3 and trails.shape[2] == 3:
        points = trails.reshape(-1, 3).astype(np.float64, copy=False)
        arrays: list[NDArray[np.float64]] = list(trails)
    else:
        arrays = [np.asarray(tr, dtype=np.float64) for tr in trails]
        for i, arr in enumerate(arrays):
            if arr.ndim != 2 or arr.shape[1] != 3:
                _array(f"trails[{i}]", arr, (None, 3))  # raises, naming the trail
        points = np.concatenate(arrays) if arrays else np.empty((0, 3))
    if not np.isfinite(points).all():
        for i, arr in enumerate(arrays):
            _array(f"trails[{i}]", arr, (None, 3))  # raises, naming the trail and index
    return points, [len(arr) for arr in arrays]


class _AgentFields(NamedTuple):
    """Agent ``i``'s name and the encoded fields that hold it."""

    name: str
    canopy_id: bytes  # SceneEntity.id
    label_text: bytes  # TextPrimitive.text
    trail_id: str
    trail_id_field: bytes  # SceneEntity.id
    child_frame: bytes  # FrameTransform.child_frame_id


@functools.lru_cache(maxsize=4096)
def _agent_fields(i: int, n: int | None = None) -> _AgentFields:
    name = agent_name(i, n)
    trail_id = f"{name}/trail"
    return _AgentFields(
        name,
        _len(_E_ID, name.encode()),
        _len(_TEXT_TEXT, name.encode()),
        trail_id,
        _len(_E_ID, trail_id.encode()),
        _len(_TF_CHILD, name.encode()),
    )


@functools.lru_cache(maxsize=64)
def _canopy_parts(radius: float, height: float, phase: int) -> tuple[bytes, bytes, bytes]:
    """Constant parts of an agent's entities (cached): the canopy before its position (with
    the phase metadata) and after it, and the trail's LinePrimitive before its points."""
    color = _phase_color(phase)
    metadata = KeyValuePair(key="phase", value=PHASE_NAMES[phase]).SerializeToString()
    cylinder = CylinderPrimitive(
        size=Vector3(x=2.0 * radius, y=2.0 * radius, z=height), bottom_scale=1.0, top_scale=1.0
    ).SerializeToString() + _len(_CYLINDER_COLOR, _color_bytes(color))
    prefix, suffix = _pose_slot(_E_CYLINDERS, _CYLINDER_POSE, cylinder)
    trail_color = _color_bytes((*color[:3], _TRAIL_ALPHA))
    return (
        _len(_E_METADATA, metadata) + prefix,
        suffix,
        _line_head(_LINE_STRIP) + _len(_LINE_COLOR, trail_color),
    )


@functools.lru_cache(maxsize=8)
def _label_parts(text_size: int) -> tuple[bytes, bytes]:
    """The label (TextPrimitive field) before its position, and after it up to its text field
    of ``text_size`` bytes (cached)."""
    tail = TextPrimitive(
        billboard=True, font_size=14.0, scale_invariant=True
    ).SerializeToString() + _len(_TEXT_COLOR, _color_bytes(_LABEL_COLOR))
    prefix, suffix = _pose_slot(_E_TEXTS, _TEXT_POSE, tail + bytes(text_size))
    return prefix, suffix[:-text_size]


@functools.lru_cache(maxsize=16)
def _target_body(cx: float, cy: float, ground: float, radius: float) -> bytes:
    """Primitives of the ``target`` entity: a disc with a cross on the ground (cached)."""
    arm = 1.5 * radius
    cross = np.array(
        [
            [cx - arm, cy, ground],
            [cx + arm, cy, ground],
            [cx, cy - arm, ground],
            [cx, cy + arm, ground],
        ]
    )
    disc = (
        _len(_CYLINDER_POSE, _pose_bytes(cx, cy, ground))
        + CylinderPrimitive(
            size=Vector3(x=2.0 * radius, y=2.0 * radius, z=0.2),
            bottom_scale=1.0,
            top_scale=1.0,
        ).SerializeToString()
        + _len(_CYLINDER_COLOR, _color_bytes((*TARGET_COLOR[:3], 0.5)))
    )
    return _len(_E_CYLINDERS, disc) + _line_bytes(
        _points_bytes(cross), _color_bytes(TARGET_COLOR), _LINE_LIST
    )


def scene_update_bytes(
    t_ns: int,
    positions: ArrayLike,
    phases: ArrayLike,
    trails: Sequence[ArrayLike],
    target_xy: ArrayLike,
    links: ArrayLike,
    extra_entities: Iterable[SceneEntity] = (),
    *,
    canopy_radius_m: float = 5.0,
    canopy_height_m: float = 1.0,
    target_radius_m: float = 10.0,
    ground_z_m: float = 0.0,
    extra_entity_bytes: Sequence[tuple[str, bytes]] = (),
) -> bytes:
    """:func:`scene_update` serialised (protobuf wire format): what the recorder logs.

    About 0.15 ms for 13 agents with 60-point trails, against 2.5 ms to build the message
    field by field and serialise it. Same parameters and checks as :func:`scene_update`;
    ``extra_entity_bytes``: more entities already serialised (e.g. :func:`line_entity_bytes`
    stamped with ``t_ns``), as (id, bytes) pairs.
    """
    pos = _array("positions", positions, (None, 3))
    n = len(pos)
    phase_arr = np.asarray(phases)
    if phase_arr.shape != (n,) or phase_arr.dtype.kind not in "iu":
        raise ValueError(
            f"phases must be an integer array of shape ({n},), got {phase_arr.dtype} "
            f"{phase_arr.shape}"
        )
    trail_points, trail_sizes = _trail_points(trails, n)
    target = _array("target_xy", target_xy, (2,))
    link_arr = np.asarray(links)
    if link_arr.size == 0:
        link_arr = np.empty((0, 2), dtype=np.intp)
    if link_arr.ndim != 2 or link_arr.shape[1] != 2 or link_arr.dtype.kind not in "iu":
        raise ValueError(f"links must be an integer array of shape (E, 2), got {link_arr.shape}")
    if link_arr.size and (link_arr.min() < 0 or link_arr.max() >= n):
        raise ValueError(f"links must index agents 0..{n - 1}, got {link_arr.tolist()}")
    radius = _scalar("canopy_radius_m", canopy_radius_m)
    height = _scalar("canopy_height_m", canopy_height_m)
    ground = _scalar("ground_z_m", ground_z_m)
    target_r = _scalar("target_radius_m", target_radius_m)
    phase_list = phase_arr.tolist()
    for phase in set(phase_list):
        _phase_color(phase)  # raises for an unknown phase

    head = _entity_head(t_ns)
    by_phase = {phase: _canopy_parts(radius, height, phase) for phase in set(phase_list)}
    points = memoryview(_points_bytes(trail_points))
    label_dz = height + 2.0
    ids: list[str] = []
    out: list[bytes | memoryview] = []  # the SceneUpdate, joined once at the end
    offset = 0
    rows = zip(pos.tolist(), phase_list, trail_sizes, strict=True)
    for i, ((x, y, z), phase, k) in enumerate(rows):
        name, id_field, text, trail_id, trail_id_field, _ = _agent_fields(i, n)
        canopy_prefix, cylinder_suffix, trail_line = by_phase[phase]
        label_prefix, label_suffix = _label_parts(len(text))
        canopy = b"".join(
            (
                head,
                id_field,
                canopy_prefix,
                _xyz(x, y, z),
                cylinder_suffix,
                label_prefix,
                _xyz(x, y, z + label_dz),
                label_suffix,
                text,
            )
        )
        trail_points_i = points[offset : offset + k * _POINT_DTYPE.itemsize]
        offset += len(trail_points_i)
        line_size = len(trail_line) + len(trail_points_i)
        line_key = _E_LINES + _varint(line_size)
        trail_size = len(head) + len(trail_id_field) + len(line_key) + line_size
        out += (_U_ENTITIES, _varint(len(canopy)), canopy)
        out += (_U_ENTITIES, _varint(trail_size), head, trail_id_field, line_key, trail_line)
        out.append(trail_points_i)
        ids += [name, trail_id]

    target_body = _target_body(float(target[0]), float(target[1]), ground, target_r)
    segments = pos[link_arr.reshape(-1)] if link_arr.size else np.empty((0, 3))
    links_body = _line_bytes(_points_bytes(segments), _color_bytes(LINK_COLOR), _LINE_LIST)
    parts = [_entity_bytes(head, "target", target_body), _entity_bytes(head, "links", links_body)]
    ids += ["target", "links"]
    stamp = timestamp(t_ns)
    for extra in extra_entities:
        copy = SceneEntity()
        copy.CopyFrom(extra)
        copy.timestamp.CopyFrom(stamp)
        ids.append(copy.id)
        parts.append(copy.SerializeToString(deterministic=True))
    for entity_id, part in extra_entity_bytes:
        ids.append(entity_id)
        parts.append(part)
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"scene entity ids must be unique, duplicated: {dup}")
    out += (_len(_U_ENTITIES, part) for part in parts)
    return b"".join(out)


def frame_transforms(t_ns: int, positions: ArrayLike, headings: ArrayLike) -> FrameTransforms:
    """Transforms ``world -> chute_XX`` for every agent.

    Parameters
    ----------
    t_ns : int
        Simulation time, ns.
    positions : array_like, shape (N, 3)
        Agent positions in ``world``, m.
    headings : array_like, shape (N,)
        Direction of forward motion, rad, from +x (east) counter-clockwise (DESIGN §3); the
        child frame is rotated by it about +z.
    """
    return FrameTransforms.FromString(frame_transforms_bytes(t_ns, positions, headings))


def frame_transforms_bytes(t_ns: int, positions: ArrayLike, headings: ArrayLike) -> bytes:
    """:func:`frame_transforms` serialised (protobuf wire format): what the recorder logs."""
    pos = _array("positions", positions, (None, 3))
    n = len(pos)
    psi = _array("headings", headings, (n,))
    head = _len(_TF_TIMESTAMP, timestamp(t_ns).SerializeToString()) + _len(
        _TF_PARENT, FRAME_ID.encode()
    )
    parts = []
    for i, ((x, y, z), h) in enumerate(zip(pos.tolist(), psi.tolist(), strict=True)):
        transform = (
            head
            + _agent_fields(i, n).child_frame
            + _TF_TRANSLATION_PREFIX
            + _xyz(x, y, z)
            + _TF_ROTATION_PREFIX
            + _xyzw(*_yaw_quaternion(h))
        )
        parts.append(_len(_TRANSFORMS, transform))
    return b"".join(parts)


def location_fix(
    t_ns: int,
    origin_lla: ArrayLike,
    xyz: ArrayLike,
    frame_id: str,
    *,
    position_covariance: ArrayLike | None = None,
) -> LocationFix:
    """Geodetic fix of a local ENU position, for Foxglove's Map panel.

    Flat-earth (local tangent plane) approximation around ``origin_lla`` on the WGS-84
    ellipsoid: with ``M`` and ``N`` the meridian and prime-vertical radii of curvature at the
    origin latitude ``φ0``,

    ``lat = φ0 + y / M``,  ``lon = λ0 + x / (N cos φ0)``,  ``alt = h0 + z``.

    The horizontal error grows like ``d^2 / R`` relative to the distance ``d`` from the origin
    (sub-metre within ~10 km); the height ignores the earth's curvature (``d^2 / 2R``, about
    2 m at 5 km). Good for a map view of a drop zone a few kilometres across, not for
    navigation, and not near the poles.

    Parameters
    ----------
    t_ns : int
        Simulation time, ns.
    origin_lla : array_like, shape (3,)
        Origin of ``world``: latitude and longitude in degrees, altitude in m.
    xyz : array_like, shape (3,)
        Position in ``world`` (east, north, up), m.
    frame_id : str
        Frame of the fix (e.g. the agent name).
    position_covariance : array_like, shape (3, 3), optional
        ENU position covariance, m^2; marked KNOWN when given, UNKNOWN otherwise.
    """
    east_north_up = _array("xyz", xyz, (3,))
    covariances = None
    if position_covariance is not None:
        covariances = _array("position_covariance", position_covariance, (3, 3))[None]
    (data,) = location_fixes_bytes(
        t_ns, origin_lla, east_north_up[None], [frame_id], position_covariances=covariances
    )
    return LocationFix.FromString(data)


def location_fixes_bytes(
    t_ns: int,
    origin_lla: ArrayLike,
    positions: ArrayLike,
    frame_ids: Sequence[str],
    *,
    position_covariances: ArrayLike | None = None,
) -> list[bytes]:
    """:func:`location_fix` of several positions, serialised (protobuf wire format).

    Parameters
    ----------
    t_ns : int
        Simulation time, ns.
    origin_lla : array_like, shape (3,)
        Origin of ``world``: latitude and longitude in degrees, altitude in m.
    positions : array_like, shape (N, 3)
        Positions in ``world`` (east, north, up), m.
    frame_ids : sequence of N str
        Frame of each fix (e.g. the agent names).
    position_covariances : array_like, shape (N, 3, 3), optional
        ENU position covariances, m^2; marked KNOWN when given, UNKNOWN otherwise.

    Returns
    -------
    list of bytes
        One serialised ``foxglove.LocationFix`` per position.
    """
    lat0, lon0, alt0 = _array("origin_lla", origin_lla, (3,)).tolist()
    if not -89.0 <= lat0 <= 89.0:
        raise ValueError(f"origin latitude must lie in [-89, 89] deg, got {lat0}")
    if not -180.0 <= lon0 <= 180.0:
        raise ValueError(f"origin longitude must lie in [-180, 180] deg, got {lon0}")
    enu = _array("positions", positions, (None, 3))
    if len(frame_ids) != len(enu):
        raise ValueError(f"frame_ids must hold one name per position ({len(enu)})")
    if position_covariances is None:
        covariance = _len(_FIX_COVARIANCE, _COVARIANCE.pack(*[0.0] * 9))
        cov_type = LocationFix.PositionCovarianceType.UNKNOWN
        covariances = [covariance] * len(enu)
    else:
        cov = _array("position_covariances", position_covariances, (len(enu), 3, 3))
        cov_type = LocationFix.PositionCovarianceType.KNOWN
        covariances = [_len(_FIX_COVARIANCE, _COVARIANCE.pack(*c)) for c in cov.reshape(-1, 9)]
    phi0 = math.radians(lat0)
    w = math.sqrt(1.0 - _WGS84_E2 * math.sin(phi0) ** 2)
    meridian_m = _WGS84_A_M * (1.0 - _WGS84_E2) / w**3
    prime_vertical_m = _WGS84_A_M / w
    tail = (
        _len(_FIX_TIMESTAMP, timestamp(t_ns).SerializeToString())
        + LocationFix(position_covariance_type=cov_type).SerializeToString()
    )
    k_lat, k_lon, k_alt = _FIX_LLA
    out = []
    for (east, north, up), frame_id, covariance in zip(
        enu.tolist(), frame_ids, covariances, strict=True
    ):
        lat = lat0 + math.degrees(north / meridian_m)
        lon = lon0 + math.degrees(east / (prime_vertical_m * math.cos(phi0)))
        if not -180.0 <= lon <= 180.0:  # across the antimeridian (not touched otherwise: exact)
            lon = (lon + 180.0) % 360.0 - 180.0
        lla = _XYZ.pack(k_lat, lat, k_lon, lon, k_alt, alt0 + up)
        out.append(lla + covariance + tail + _len(_FIX_FRAME_ID, frame_id.encode()))
    return out


def log_message(t_ns: int, level: str, text: str, name: str) -> Log:
    """A ``foxglove.Log`` event (sail opened, GPS lost, emergency, landing, near miss).

    Parameters
    ----------
    t_ns : int
        Simulation time, ns.
    level : str
        One of :data:`LOG_LEVELS` (``"INFO"``, ``"WARNING"``, ``"ERROR"``, ...).
    text : str
        The message.
    name : str
        Who logs it (an agent name or a component such as ``"safety"``).
    """
    if level not in LOG_LEVELS:
        raise ValueError(f"log level must be one of {', '.join(LOG_LEVELS)}, got {level!r}")
    return Log(timestamp=timestamp(t_ns), level=Log.Level.Value(level), message=text, name=name)
