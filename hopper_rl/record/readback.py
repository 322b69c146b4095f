"""Read a recording back without a viewer (tests, analysis): rows per entity, component values.

``rerun.chunk.RrdReader(path).stream()`` yields the file's chunks; each chunk converts to a
``pyarrow.RecordBatch`` whose columns are the row ids, one column per timeline (``episode``,
``frame``) and one list column per component, named ``Archetype:field`` (e.g.
``Scalars:scalars``, ``LineStrips2D:strips``). One chunk may hold many rows and one entity may be
split over many chunks, so values are concatenated and sorted by a timeline.
"""

from __future__ import annotations

import math
import pathlib
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

from rerun.chunk import RrdReader


def _norm(entity: str) -> str:
    return "/" + entity.strip("/")


def row_counts(path: pathlib.Path | str) -> dict[str, int]:
    """Rows per entity path (leading ``/``), summed over the recording's chunks."""
    counts: dict[str, int] = defaultdict(int)
    for chunk in RrdReader(path).stream():
        counts[chunk.entity_path] += chunk.num_rows
    return dict(counts)


def component_values(
    path: pathlib.Path | str, entity: str, component: str, timeline: str | None = None
) -> list[tuple[int | None, Any]]:
    """``(time, value)`` for every row of ``entity`` that has ``component``, sorted by ``timeline``.

    ``time`` is None for static rows or when ``timeline`` is None; ``value`` is the row's Python
    value (a list: a component batch), e.g. ``[[[x, y], ...]]`` for one 2-D line strip.
    """
    want = _norm(entity)
    out: list[tuple[int | None, Any]] = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != want:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        values = batch.column(component).to_pylist()
        if timeline is not None and timeline in batch.schema.names:
            times = batch.column(timeline).to_pylist()
        else:
            times = [None] * len(values)
        out.extend((t, v) for t, v in zip(times, values, strict=True) if v is not None)
    if timeline is not None:
        out.sort(key=lambda tv: -1 if tv[0] is None else tv[0])
    return out


def scalars(path: pathlib.Path | str, entity: str, timeline: str = "episode") -> list[tuple[int, float]]:
    """``(time, value)`` of a Scalars entity (one scalar per row), sorted by time."""
    return [(int(t), float(v[0])) for t, v in component_values(path, entity, "Scalars:scalars", timeline)
            if t is not None]


def cells_of(points: Sequence[Sequence[float]]) -> list[tuple[int, int]]:
    """Cells of a read-back 2-D strip: the inverse of :func:`hopper_rl.record.geometry.cell_centres`."""
    return [(int(math.floor(x)), int(math.floor(y))) for x, y in points]
