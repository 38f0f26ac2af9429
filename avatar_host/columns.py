"""The state streams logged as columns: rows gathered per entity, sent as one chunk per entity.

`rec.log` costs ≈ 60 µs a row (building the archetype in Python). Here a row is a few floats appended
to a list, and a flush sends each entity's rows as one chunk (`rerun_bindings.send_arrow_chunk`, what
`rr.send_columns` does less its per-call Python), with the `stamp` and `seq/<key>` time columns of
every row. What is flushed goes to the sinks at once, past Rerun's batcher.

The cost is per chunk, hardly per row: building its arrow arrays, Rerun converting and encoding it
(measured on the avatar-bench machine: ≈ 0.15 ms of CPU per one-row chunk, ≈ 0.17 ms for twenty
rows). So the avatar sends few chunks: the joints as rows of one entity (their named frames place
them, not the entity), and its plots less often than its scene (see `daemon.AvatarConfig`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun_bindings as bindings

from avatar_host.recording import STAMP_TIMELINE, seq_timeline

TRANSLATION_WIDTH = 3
QUATERNION_WIDTH = 4
TRANSFORM_WIDTH = TRANSLATION_WIDTH + QUATERNION_WIDTH
FRAME_CACHE_ENTRIES = 256  # distinct frame lists of a flush: a handful per entity


def _descriptors() -> dict[str, tuple[rr.ComponentDescriptor, pa.DataType]]:
    """Rerun's own descriptors and arrow types of the components logged here (built once)."""
    transform = rr.Transform3D.columns(
        translation=[[0.0, 0.0, 0.0]],
        quaternion=[[0.0, 0.0, 0.0, 1.0]],
        parent_frame=["a"],
        child_frame=["b"],
    )
    scalars = rr.Scalars.columns(scalars=[0.0])
    found: dict[str, tuple[rr.ComponentDescriptor, pa.DataType]] = {}
    for column in (*transform, *scalars):
        descriptor = column.component_descriptor()
        found[descriptor.component] = (descriptor, column.as_arrow_array().type.value_type)
    return found


_COMPONENTS = _descriptors()
TRANSLATION = _COMPONENTS["Transform3D:translation"]
QUATERNION = _COMPONENTS["Transform3D:quaternion"]
PARENT_FRAME = _COMPONENTS["Transform3D:parent_frame"][0]
CHILD_FRAME = _COMPONENTS["Transform3D:child_frame"][0]
SCALARS = _COMPONENTS["Scalars:scalars"][0]


@lru_cache(maxsize=64)
def _offsets(rows: int, width: int) -> pa.Array:
    """List offsets of `rows` rows of `width` items each."""
    return pa.array(np.arange(0, rows * width + 1, width, dtype=np.int32))


def _unit_rows(values: pa.Array) -> pa.Array:
    """One value per row (a chunk's component column holds a list per row)."""
    return pa.ListArray.from_arrays(_offsets(len(values), 1), values)


@lru_cache(maxsize=FRAME_CACHE_ENTRIES)
def _frames(names: tuple[str, ...]) -> pa.Array:
    """A frame-name column (the same few lists come again each flush, so they are built once)."""
    return _unit_rows(pa.array(names, pa.utf8()))


def _fixed(kind: tuple[rr.ComponentDescriptor, pa.DataType], flat: pa.Array) -> pa.Array:
    """One fixed-size value (a translation, a quaternion) per row, from its row-major floats."""
    return _unit_rows(pa.FixedSizeListArray.from_arrays(flat, type=kind[1]))


@dataclass(slots=True)
class EntityRows:
    """Rows waiting for one entity, all of one message key (so all carry its seq timeline)."""

    entity: str
    key: str
    width: int  # floats per row
    transform: bool  # Transform3D rows (translation, quaternion), else Scalars rows
    framed: bool  # transforms with parent and child frames
    stamps_ns: list[int] = field(default_factory=list)
    seqs: list[int] = field(default_factory=list)
    values: list[float] = field(default_factory=list)
    parents: list[str] = field(default_factory=list)
    children: list[str] = field(default_factory=list)

    def columns(self) -> dict[rr.ComponentDescriptor, pa.Array]:
        if not self.transform:
            values = pa.array(self.values, pa.float64())
            return {SCALARS: pa.ListArray.from_arrays(_offsets(len(self.seqs), self.width), values)}
        poses = np.array(self.values, dtype=np.float32).reshape(-1, TRANSFORM_WIDTH)
        columns = {
            TRANSLATION[0]: _fixed(TRANSLATION, pa.array(poses[:, :TRANSLATION_WIDTH].ravel())),
            QUATERNION[0]: _fixed(QUATERNION, pa.array(poses[:, TRANSLATION_WIDTH:].ravel())),
        }
        if self.framed:
            columns[PARENT_FRAME] = _frames(tuple(self.parents))
            columns[CHILD_FRAME] = _frames(tuple(self.children))
        return columns


@dataclass(slots=True)
class Columns:
    """Rows gathered until `flush`; `oldest_ns` is when the oldest waiting row came (monotonic ns)."""

    rec: rr.RecordingStream
    pending: dict[str, EntityRows] = field(default_factory=dict)
    oldest_ns: int | None = None
    rows: int = 0

    def _rows(
        self, entity: str, key: str, width: int, transform: bool, framed: bool, now_ns: int
    ) -> EntityRows:
        rows = self.pending.get(entity)
        if rows is None or (rows.key, rows.width, rows.transform, rows.framed) != (
            key,
            width,
            transform,
            framed,
        ):
            if rows is not None:
                self._send(rows)  # a different shape on the same entity: what waits goes first
            rows = self.pending[entity] = EntityRows(entity, key, width, transform, framed)
        if self.oldest_ns is None:
            self.oldest_ns = now_ns
        self.rows += 1
        return rows

    def scalars(
        self, entity: str, key: str, stamp_ns: int, seq: int, values: Sequence[float], now_ns: int
    ) -> None:
        rows = self._rows(entity, key, len(values), False, False, now_ns)
        rows.stamps_ns.append(stamp_ns)
        rows.seqs.append(seq)
        rows.values.extend(values)

    def transform(
        self,
        entity: str,
        key: str,
        stamp_ns: int,
        seq: int,
        pose: Sequence[float],
        now_ns: int,
        frames: tuple[str, str] | None = None,
    ) -> None:
        """`pose`: translation (m) then quaternion [x, y, z, w]; `frames`: (parent, child), or the
        entity's own frames. Several named child frames may share one entity (one row each)."""
        rows = self._rows(entity, key, TRANSFORM_WIDTH, True, frames is not None, now_ns)
        rows.stamps_ns.append(stamp_ns)
        rows.seqs.append(seq)
        rows.values.extend(pose)
        if frames is not None:
            rows.parents.append(frames[0])
            rows.children.append(frames[1])

    def due(self, now_ns: int, window_ns: int) -> bool:
        return self.oldest_ns is not None and now_ns - self.oldest_ns >= window_ns

    def wait_s(self, now_ns: int, window_ns: int, longest_s: float) -> float:
        """How long the loop may sleep before the oldest waiting row is due."""
        if self.oldest_ns is None:
            return longest_s
        return min(longest_s, max(0.0, (self.oldest_ns + window_ns - now_ns) * 1e-9))

    def flush(self) -> int:
        """Send every waiting row (one chunk per entity); returns how many."""
        sent = self.rows
        for rows in self.pending.values():
            self._send(rows)
        self.pending.clear()
        self.oldest_ns, self.rows = None, 0
        return sent

    def _send(self, rows: EntityRows) -> None:
        timelines = {
            STAMP_TIMELINE: pa.array(rows.stamps_ns, pa.timestamp("ns")),
            seq_timeline(rows.key): pa.array(rows.seqs, pa.int64()),
        }
        bindings.send_arrow_chunk(rows.entity, timelines, rows.columns(), self.rec.to_native())
