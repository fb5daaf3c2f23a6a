"""Reading a .rrd back for tests: components per entity, with their archetypes and rows."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class EntityData:
    """What one entity holds: archetypes seen, and each component's rows in (capture_time) order."""

    archetypes: set[str] = field(default_factory=set)
    rows: dict[str, list[tuple[int, Any]]] = field(default_factory=lambda: defaultdict(list))
    static: bool = False

    def values(self, component: str) -> list[Any]:
        return [value for _, value in sorted(self.rows[component], key=lambda row: row[0])]


def read_rrd(path: Path, *, blueprint: bool = False) -> dict[str, EntityData]:
    """Entities of the recording (or of its blueprint) in an .rrd written by `vtlog view`."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    [store] = reader.blueprints() if blueprint else reader.recordings()
    entities: dict[str, EntityData] = defaultdict(EntityData)
    for chunk in reader.stream(store=store).to_chunks():
        batch = chunk.to_record_batch()
        entity = entities[str(chunk.entity_path)]
        entity.static = entity.static or chunk.is_static
        # Nanosecond timestamps as integers (to_pylist would round them to microseconds).
        times = (
            [0 if t is None else int(t) for t in batch.column("capture_time").cast("int64").to_pylist()]
            if "capture_time" in batch.schema.names
            else [0] * batch.num_rows
        )
        for column in batch.schema:
            meta = column.metadata or {}
            if meta.get(b"rerun:kind") != b"data":
                continue
            if b"rerun:archetype" in meta:
                entity.archetypes.add(meta[b"rerun:archetype"].decode().rsplit(".", 1)[-1])
            for time, value in zip(times, batch.column(column.name).to_pylist(), strict=True):
                entity.rows[column.name].append((time, value))
    return dict(entities)
