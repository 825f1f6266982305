"""Paths as plain data (JSON), for scenario files and for the autopilot process's flags.

A path is a list of segments, each `{"type": "line", "start": [x, y, z], "end": [...],
"extend": false}` or `{"type": "helix", "centre_x": ..., "centre_y": ..., "radius": ...,
"clockwise": true, "start_angle": ..., "start_z": ..., "dz_per_rad": ..., "turns": ...}`
(NED metres and radians; `turns` may be "inf").
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

from autopilot.path import Helix, Line, PathSequence, Segment

_TYPES: dict[str, type] = {"line": Line, "helix": Helix}


def segment_to_dict(segment: Segment) -> dict[str, Any]:
    for name, cls in _TYPES.items():
        if isinstance(segment, cls):
            data = asdict(segment)
            if name == "helix" and math.isinf(data["turns"]):
                data["turns"] = "inf"
            return {"type": name, **data}
    raise TypeError(f"cannot serialise path segment {segment!r}")


def segment_from_dict(data: dict[str, Any], index: int = 0) -> Segment:
    """One segment; ValueError naming the segment index and what is wrong."""
    kind = data.get("type")
    cls = _TYPES.get(kind)  # type: ignore[arg-type]
    if cls is None:
        raise ValueError(f"path segment {index}: type must be one of {sorted(_TYPES)}, got {kind!r}")
    fields = {k: v for k, v in data.items() if k != "type"}
    try:
        if cls is Line:
            fields["start"] = tuple(float(c) for c in fields["start"])
            fields["end"] = tuple(float(c) for c in fields["end"])
        else:
            fields = {k: (v if k == "clockwise" else float(v)) for k, v in fields.items()}
        return cls(**fields)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"path segment {index} ({kind}): {exc}") from exc


def path_to_dicts(path: PathSequence) -> list[dict[str, Any]]:
    return [segment_to_dict(s) for s in path.segments]


def path_from_dicts(items: list[dict[str, Any]]) -> PathSequence:
    if not isinstance(items, list) or not items:
        raise ValueError("a path needs a non-empty list of segments")
    return PathSequence(tuple(segment_from_dict(d, i) for i, d in enumerate(items)))
