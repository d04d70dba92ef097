"""The 3D scene of a log in layers (issue 14): one ``foxglove.SceneUpdate`` topic per layer, so
that a user switches each on and off in the 3D panel's topic list, and entities that stop being
drawn are deleted.

Layers and their topics (:data:`LAYER_TOPICS`):

- ``canopies`` (``/swarm/scene``): each agent's canopy, a flat cylinder coloured by phase with an
  arrow along its heading, drawn **in the agent's own frame** ``chute_XX`` (the ``/tf``
  transforms ``world -> chute_XX`` carry position and heading), and the target on the ground;
- ``labels``: the agents' names, in their own frames, above the canopies;
- ``trails``: the path flown by each agent over the last ``[record] trail_s``, and the true
  centroid's (``centroid/track``), in ``world``;
- ``links``: the communication graph (one LINE_LIST);
- ``cells``, ``cones``, ``ellipses``: the Voronoi cells, the unicycles' motion predictions and
  the κσ ellipses of the own-position estimates, at each agent's height;
- ``guidance``: a cross at the guidance's mean desired centroid (``centroid/desired``).

Every entity has lifetime 0 and keeps its id from one update to the next, so Foxglove replaces it
in place; an id drawn in a layer's last update and not in this one is deleted
(``SceneUpdate.deletions``, MATCHING_ID): a landed agent's cell and cone disappear, so does the
ellipse of an agent whose estimate is no longer logged. ``[record] scene_decimation`` writes a
layer only every k-th recorded step (its entities stay drawn in between).

The messages are built in the protobuf wire format like those of :mod:`cosim.log.scene`: the
canopies and labels in their agents' frames do not change from step to step except for their
timestamp and phase colour, so they are serialised once per agent and phase.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from foxglove_schemas_protobuf.ArrowPrimitive_pb2 import ArrowPrimitive
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneEntityDeletion_pb2 import SceneEntityDeletion
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

from .scene import (
    _LABEL_COLOR,
    _LINE_LIST,
    _LINE_STRIP,
    _TRAIL_ALPHA,
    CENTROID_COLOR,
    LINK_COLOR,
    PHASE_COLORS,
    PHASE_NAMES,
    SCENE_TOPIC,
    _color_bytes,
    _entity_bytes,
    _entity_head,
    _key,
    _len,
    _line_bytes,
    _points_bytes,
    _target_body,
    timestamp,
)

__all__ = ["LAYERS", "LAYER_TOPICS", "SceneLayers", "canopy_entity_bytes", "label_entity_bytes"]

#: the layers, in the order they are written
LAYERS: tuple[str, ...] = ("canopies", "labels", "trails", "links", "cells", "cones", "ellipses",
                           "guidance")  # fmt: skip
#: the topic of each layer
LAYER_TOPICS: dict[str, str] = {
    layer: SCENE_TOPIC if layer == "canopies" else f"{SCENE_TOPIC}/{layer}" for layer in LAYERS
}

_U_DELETIONS = _key(SceneUpdate, "deletions")
_U_ENTITIES = _key(SceneUpdate, "entities")
_E_TIMESTAMP = _key(SceneEntity, "timestamp")
_ARROW_COLOR = (1.0, 1.0, 1.0, 0.9)
_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def _color(rgba: Sequence[float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


@functools.lru_cache(maxsize=4096)
def _canopy_rest(name: str, phase: int, radius: float, height: float) -> bytes:
    """A canopy entity without its timestamp (cached per agent and phase)."""
    entity = SceneEntity(
        frame_id=name, id=name, frame_locked=True,
        metadata=[KeyValuePair(key="phase", value=PHASE_NAMES[phase])],
        cylinders=[CylinderPrimitive(
            pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=_IDENTITY),
            size=Vector3(x=2.0 * radius, y=2.0 * radius, z=height), bottom_scale=1.0,
            top_scale=1.0, color=_color(PHASE_COLORS[phase]))],
        arrows=[ArrowPrimitive(
            pose=Pose(position=Vector3(x=0.0, y=0.0, z=height), orientation=_IDENTITY),
            shaft_length=1.2 * radius, shaft_diameter=0.15 * radius, head_length=0.5 * radius,
            head_diameter=0.4 * radius, color=_color(_ARROW_COLOR))],
    )  # fmt: skip
    return entity.SerializeToString(deterministic=True)


@functools.lru_cache(maxsize=4096)
def _label_rest(name: str, dz: float) -> bytes:
    entity = SceneEntity(
        frame_id=name, id=f"{name}/label", frame_locked=True,
        texts=[TextPrimitive(pose=Pose(position=Vector3(x=0.0, y=0.0, z=dz), orientation=_IDENTITY),
                             billboard=True, font_size=14.0, scale_invariant=True,
                             color=_color(_LABEL_COLOR), text=name)],
    )  # fmt: skip
    return entity.SerializeToString(deterministic=True)


def _stamp(t_ns: int) -> bytes:
    return _len(_E_TIMESTAMP, timestamp(t_ns).SerializeToString())


def canopy_entity_bytes(t_ns: int, name: str, phase: int, radius_m: float,
                        height_m: float = 1.0) -> bytes:  # fmt: skip
    """The canopy of agent ``name`` in its own frame (a cylinder coloured by ``phase``, an
    arrow along +x: its heading), serialised."""
    return _stamp(t_ns) + _canopy_rest(name, int(phase), float(radius_m), float(height_m))


def label_entity_bytes(t_ns: int, name: str, dz_m: float) -> bytes:
    """The label of agent ``name``, ``dz_m`` above its frame's origin, serialised."""
    return _stamp(t_ns) + _label_rest(name, float(dz_m))


@functools.lru_cache(maxsize=4096)
def _deletion_rest(entity_id: str) -> bytes:
    return SceneEntityDeletion(type=SceneEntityDeletion.Type.MATCHING_ID,
                               id=entity_id).SerializeToString()  # fmt: skip


class SceneLayers:
    """Builds each layer's SceneUpdate of a step and remembers what each layer drew, so that
    what is no longer drawn is deleted. ``decimation``: layer -> k, a layer is written every
    k-th call of :meth:`updates` (1: every one)."""

    def __init__(self, names: Sequence[str], *, canopy_radius_m: float,
                 target_xy: Sequence[float], decimation: Mapping[str, int] | None = None,
                 canopy_height_m: float = 1.0):  # fmt: skip
        self.names = list(names)
        self.radius = float(canopy_radius_m)
        self.height = float(canopy_height_m)
        self.target = (float(target_xy[0]), float(target_xy[1]))
        self.decimation = {layer: 1 for layer in LAYERS}
        for layer, k in (decimation or {}).items():
            if layer not in LAYER_TOPICS:
                raise ValueError(f"scene_decimation: unknown layer {layer!r} (one of "
                                 f"{', '.join(LAYERS)})")  # fmt: skip
            if isinstance(k, bool) or not isinstance(k, int) or k < 1:
                raise ValueError(f"scene_decimation.{layer} must be an integer >= 1, not {k!r}")
            self.decimation[layer] = k
        self.drawn: dict[str, list[str]] = {layer: [] for layer in LAYERS}
        self.calls = 0
        #: the trails are drawn for the first ``detail`` agents
        self.detail = len(self.names)

    def due(self, layer: str) -> bool:
        """Whether ``layer`` is written at this call of :meth:`updates`."""
        return self.calls % self.decimation[layer] == 0

    def updates(self, t_ns: int, phases: np.ndarray, trails: np.ndarray, trail_count: int,
                centroid_track: np.ndarray, link_points: np.ndarray,
                extra: Mapping[str, Iterable[tuple[str, bytes]]]
                ) -> list[tuple[str, bytes]]:  # fmt: skip
        """(topic, serialised SceneUpdate) of every layer due at ``t_ns``.

        phases : (N,) int;  trails : (N, K, 3) the last ``trail_count`` positions of each agent
        (world, m);  centroid_track : (K', 3);  link_points : (2E, 3) the ends of the links;
        extra : layer -> (entity id, serialised entity) for the cells, cones, ellipses and
        guidance layers.
        """
        head = _entity_head(t_ns)
        out: list[tuple[str, bytes]] = []
        for layer in LAYERS:
            if not self.due(layer):
                continue
            if layer == "canopies":
                entities = [(name, canopy_entity_bytes(t_ns, name, p, self.radius, self.height))
                            for name, p in zip(self.names, phases.tolist(), strict=True)]
                entities.append(("target", _entity_bytes(
                    head, "target", _target_body(*self.target, 0.0, 2.0 * self.radius))))
            elif layer == "labels":
                dz = self.height + 2.0
                entities = [(f"{name}/label", label_entity_bytes(t_ns, name, dz))
                            for name in self.names]  # fmt: skip
            elif layer == "trails":
                entities = []
                for i, name in enumerate(self.names[: self.detail]):
                    color = _color_bytes((*PHASE_COLORS[int(phases[i])][:3], _TRAIL_ALPHA))
                    body = _line_bytes(_points_bytes(trails[i, :trail_count]), color, _LINE_STRIP)
                    entities.append((f"{name}/trail", _entity_bytes(head, f"{name}/trail", body)))
                if len(centroid_track):
                    body = _line_bytes(_points_bytes(centroid_track),
                                       _color_bytes(CENTROID_COLOR), _LINE_STRIP)
                    entities.append(("centroid/track",
                                     _entity_bytes(head, "centroid/track", body)))
            elif layer == "links":
                body = _line_bytes(_points_bytes(link_points), _color_bytes(LINK_COLOR),
                                   _LINE_LIST)  # fmt: skip
                entities = [("links", _entity_bytes(head, "links", body))]
            else:
                entities = list(extra.get(layer, ()))
                if not entities and not self.drawn[layer]:
                    continue  # nothing to draw, nothing to delete: no message (nor topic)
            out.append((LAYER_TOPICS[layer], self._update(layer, t_ns, entities)))
        self.calls += 1
        return out

    def _update(self, layer: str, t_ns: int, entities: list[tuple[str, bytes]]) -> bytes:
        ids = [entity_id for entity_id, _ in entities]
        if len(set(ids)) != len(ids):
            dup = sorted({i for i in ids if ids.count(i) > 1})
            raise ValueError(f"scene layer {layer}: entity ids must be unique, duplicated: {dup}")
        now = set(ids)
        gone = [entity_id for entity_id in self.drawn[layer] if entity_id not in now]
        self.drawn[layer] = ids
        stamp = timestamp(t_ns).SerializeToString()
        parts: list[bytes] = [
            _len(_U_DELETIONS, _len(_key(SceneEntityDeletion, "timestamp"), stamp)
                 + _deletion_rest(entity_id))
            for entity_id in gone
        ]  # fmt: skip
        parts += [_len(_U_ENTITIES, data) for _, data in entities]
        return b"".join(parts)
