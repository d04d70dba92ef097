"""The Foxglove layout that goes with a log (``<log stem>.layout.json``), built from what the log
holds (issue 14): a panel only for the topics recorded, per-agent plot series capped
(``[record] plot_series``, 16 by default) with the swarm's min / mean / max beyond, colours set,
and the 3D camera looking at the release box and the target.

Which panel answers which question (the README's Foxglove section):

- **Swarm (3D)**: where is everyone, what does each see? The scene layers of
  :mod:`cosim.log.layers`, each a topic to switch on and off.
- **Safety**: how close did they come? ``/swarm/metrics``: the smallest separation now and so
  far, beside the collision and near-miss distances.
- **Landing**: where does the centroid land? The centroid's distance to the target, the
  agents landed.
- **Altitude**, **Vertical speed**: per agent (``/chute_XX/truth``), or the spread of
  ``/swarm/truth_stats``.
- **Localization error**: per agent (``/chute_XX/estimate_error``), or the spread of
  ``/swarm/estimate_error_stats``.
- **Guidance**: the IK's centroid error per agent (``/chute_XX/guidance``).
- **Map**: the true positions and the GPS fixes with their covariances (``/chute_XX/location``,
  ``/chute_XX/gps_fix``).
- **Events**: ``/events`` (canopy opened, landed, emergencies, near misses, collisions).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any

from .layers import LAYER_TOPICS
from .scene import EVENTS_TOPIC, FRAME_ID, agent_name, agent_topic

__all__ = ["build_layout", "layout_path", "write_layout", "PALETTE"]

PARTIAL_SUFFIX = ".partial"  # as the recorder's

#: series colours (a colour-blind-safe cycle: Okabe–Ito, then Tableau)
PALETTE = ("#0072b2", "#e69f00", "#009e73", "#d55e00", "#cc79a7", "#56b4e9", "#f0e442",
           "#8c564b", "#17becf", "#bcbd22", "#7f7f7f", "#e377c2", "#1f77b4", "#ff7f0e",
           "#2ca02c", "#9467bd")  # fmt: skip
_SPREAD_COLORS = {"min": "#56b4e9", "mean": "#f0f0f0", "max": "#d55e00"}


def layout_path(log_path: str | os.PathLike[str]) -> Path:
    """Layout file that goes with a log: ``logs/drop-7.mcap`` -> ``logs/drop-7.layout.json``."""
    log = Path(log_path)
    return log.with_name(log.stem + ".layout.json")


def _series(value: str, label: str, color: str) -> dict[str, Any]:
    return {"value": value, "label": label, "enabled": True, "color": color,
            "timestampMethod": "receiveTime"}  # fmt: skip


def _plot(title: str, paths: list[dict[str, Any]]) -> dict[str, Any]:
    return {"title": title, "paths": paths, "showXAxisLabels": True, "showYAxisLabels": True,
            "showLegend": True, "legendDisplay": "floating", "showPlotValuesInLegend": False,
            "isSynced": True, "xAxisVal": "timestamp", "sidebarDimension": 240}  # fmt: skip


def _per_agent(topics: Collection[str], n: int, cap: int, signal: str, field: str,
               swarm_topic: str, swarm_field: str) -> list[dict[str, Any]]:  # fmt: skip
    """One series per agent (``/chute_XX/<signal>.<field>``) up to ``cap`` agents, else the
    swarm's min / mean / max (``<swarm_topic>.<swarm_field>.min``, ...)."""
    if n <= cap:
        swarm = f"/swarm/{signal}"  # the swarm topic of a signal, in a large swarm's log
        return [_series(f"{agent_topic(i, signal, n)}.{field}" if agent_topic(i, signal, n)
                        in topics else f"{swarm}.agents[{i}].{field}",
                        f"{agent_name(i, n)} {field}", PALETTE[i % len(PALETTE)])
                for i in range(n) if agent_topic(i, signal, n) in topics or swarm in topics]
    if swarm_topic not in topics:
        return []
    return [_series(f"{swarm_topic}.{swarm_field}.{k}", f"{k} over {n} agents", color)
            for k, color in _SPREAD_COLORS.items()]  # fmt: skip


def _camera(release_m: Sequence[float], spread_m: Sequence[float],
            target_xy: Sequence[float]) -> dict[str, Any]:  # fmt: skip
    """A 3D camera looking at the middle of the release box and the target, far enough back to
    hold both (Foxglove's orbit camera: target, distance, phi from the vertical, theta)."""
    rx, ry, rz = (float(v) for v in release_m)
    sx, sy, sz = (float(v) for v in spread_m)
    tx, ty = (float(v) for v in target_xy)
    cx, cy, cz = 0.5 * (rx + tx), 0.5 * (ry + ty), 0.5 * (rz + sz / 2.0)
    extent = max(math.hypot(rx - tx, ry - ty) + max(sx, sy), rz + sz / 2.0, 100.0)
    return {"perspective": True, "distance": 1.6 * extent, "phi": 60, "thetaOffset": 35,
            "target": [cx, cy, cz], "targetOffset": [0, 0, 0],
            "targetOrientation": [0, 0, 0, 1], "fovy": 45, "near": 0.5,
            "far": max(20000.0, 10.0 * extent)}  # fmt: skip


def _three_d(topics: Collection[str], camera: dict[str, Any]) -> dict[str, Any]:
    return {
        "title": "Swarm (world, ENU)", "cameraState": camera, "followMode": "follow-none",
        "followTf": FRAME_ID,
        "scene": {"enableStats": False, "backgroundColor": "#15181d",
                  "transforms": {"showLabel": False, "axisScale": 5}},
        "transforms": {},
        "topics": {t: {"visible": True} for t in LAYER_TOPICS.values() if t in topics},
        "layers": {"ground-grid": {
            "visible": True, "frameLocked": True, "label": "Ground (100 m grid)",
            "instanceId": "ground-grid", "layerId": "foxglove.Grid", "frameId": FRAME_ID,
            "size": 2000, "divisions": 20, "lineWidth": 1, "color": "#248eff80",
            "position": [camera["target"][0], camera["target"][1], 0],
            "rotation": [0, 0, 0], "order": 1}},
        "imageMode": {},
    }  # fmt: skip


def build_layout(topics: Collection[str], n_agents: int, *,
                 release_m: Sequence[float] = (500.0, 500.0, 1000.0),
                 spread_m: Sequence[float] = (500.0, 500.0, 500.0),
                 target_xy: Sequence[float] = (0.0, 0.0), plot_series: int = 16,
                 near_miss: bool = True) -> dict[str, Any]:  # fmt: skip
    """The layout of a log of ``n_agents`` holding ``topics``: its panels, their configs and
    the tree that places them (panels without a topic are left out)."""
    if n_agents < 1:
        raise ValueError(f"n_agents must be >= 1, got {n_agents}")
    n, cap = n_agents, plot_series
    panels: dict[str, dict[str, Any]] = {}
    if any(t in topics for t in LAYER_TOPICS.values()):
        panels["3D!swarm"] = _three_d(topics, _camera(release_m, spread_m, target_xy))
    if "/swarm/metrics" in topics:
        m = "/swarm/metrics"
        safety = [_series(f"{m}.separation_m", "separation now", PALETTE[0]),
                  _series(f"{m}.min_separation_m", "smallest so far", PALETTE[1]),
                  _series(f"{m}.collision_m", "collision (2 δ)", "#ff0000")]
        if near_miss:
            safety.append(_series(f"{m}.near_miss_m", "near miss", "#ffa500"))
        panels["Plot!safety"] = _plot("Safety: separation (m)", safety)
        panels["Plot!landing"] = _plot("Landing: centroid to target (m), agents landed", [
            _series(f"{m}.centroid_error_m", "centroid error", PALETTE[2]),
            _series(f"{m}.rms_to_target_m", "RMS to target", PALETTE[5]),
            _series(f"{m}.landed", "landed", PALETTE[4])])  # fmt: skip
    for panel, title, signal, field, swarm, swarm_field in (
        ("Plot!altitude", "Altitude z (m)", "truth", "z", "/swarm/truth_stats", "z"),
        ("Plot!sink_rate", "Vertical speed vz (m/s, < 0 while falling)", "truth", "vz",
         "/swarm/truth_stats", "vz"),
        ("Plot!estimate_error", "Localization error |estimate - truth| (m)", "estimate_error",
         "horizontal", "/swarm/estimate_error_stats", "horizontal"),
        ("Plot!guidance", "Guidance: IK centroid error |c_d - f(x)| (m)", "guidance",
         "ik_error_m", "", ""),
    ):  # fmt: skip
        paths = _per_agent(topics, n, cap, signal, field, swarm, swarm_field)
        if paths:
            panels[panel] = _plot(title, paths)
    fixes = [t for i in range(min(n, cap)) for t in (agent_topic(i, "location", n),
                                                     agent_topic(i, "gps_fix", n)) if t in topics]
    if fixes:
        panels["map!location"] = {"title": "Map (truth, GPS fixes)", "layer": "map",
                                  "zoomLevel": 16, "followTopic": fixes[0],
                                  "disabledTopics": [], "topicColors": {
                                      t: PALETTE[k % len(PALETTE)] for k, t in enumerate(fixes)}}
    if EVENTS_TOPIC in topics:
        panels["RosOut!events"] = {"title": "Events", "topicToRender": EVENTS_TOPIC,
                                   "searchTerms": [], "minLogLevel": 1}  # fmt: skip
    if not panels:
        raise ValueError("no topic of the log has a panel: nothing to lay out")
    return {"configById": panels, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1}, "layout": _tree(list(panels))}


def _tree(ids: list[str]) -> str | dict[str, Any]:
    """The 3D panel on the left, the others stacked on the right (plots above, map and events
    below)."""
    left = [i for i in ids if i.startswith("3D!")]
    right = [i for i in ids if not i.startswith("3D!")]

    def stack(items: list[str], direction: str) -> str | dict[str, Any]:
        if len(items) == 1:
            return items[0]
        return {"direction": direction, "first": items[0], "second": stack(items[1:], direction),
                "splitPercentage": 100.0 / len(items)}  # fmt: skip

    plots = [i for i in right if i.startswith("Plot!")]
    rest = [i for i in right if not i.startswith("Plot!")]
    parts = [p for p in (stack(plots, "column") if plots else None,
                         stack(rest, "row") if rest else None) if p is not None]  # fmt: skip
    if not right:
        return left[0]
    side = parts[0] if len(parts) == 1 else {"direction": "column", "first": parts[0],
                                             "second": parts[1], "splitPercentage": 65}
    if not left:
        return side
    return {"direction": "row", "first": left[0], "second": side, "splitPercentage": 55}


def write_layout(log_path: str | os.PathLike[str], n_agents: int = 1,
                 topics: Collection[str] | None = None, **view: Any) -> Path:
    """Write the layout of a log next to it, as ``<log stem>.layout.json`` (to a temporary
    name, then renamed). ``topics``: the log's topics (None: every topic a full recording of
    ``n_agents`` would hold); ``view``: the keywords of :func:`build_layout`."""
    if topics is None:
        topics = full_topics(n_agents)
    layout = build_layout(topics, n_agents, **view)
    out = layout_path(log_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + PARTIAL_SUFFIX)
    tmp.write_text(json.dumps(layout, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, out)
    return out


def full_topics(n_agents: int) -> set[str]:
    """The topics with a panel in a full recording of ``n_agents``."""
    per_agent = ("truth", "estimate_error", "guidance", "location", "gps_fix")
    return ({agent_topic(i, s, n_agents) for i in range(n_agents) for s in per_agent}
            | set(LAYER_TOPICS.values())
            | {"/swarm/metrics", "/swarm/truth_stats", "/swarm/estimate_error_stats",
               EVENTS_TOPIC})
