"""The state streams logged as columns: rows gathered per entity, sent as one chunk per entity.

`rec.log` costs ≈ 60 µs a row (building the archetype in Python). Here a row is a few floats appended
to a list, and a flush sends each entity's rows as one chunk (`rerun_bindings.send_arrow_chunk`, what
`rr.send_columns` does less its per-call Python). What is flushed goes to the sinks at once, past
Rerun's batcher.

The cost is per chunk, hardly per row: building its arrow arrays, handing them to Rerun, which
converts and encodes them (measured on the avatar-bench machine: ≈ 0.22 ms of the avatar's main
thread for a one-row chunk, ≈ 0.27 ms for twelve rows). So the avatar sends few chunks:
- the scene's transforms (the vehicle's, every moving joint's, the objects') are rows of one entity,
  placed by their named parent and child frames, and one sim tick's rows go as one chunk; they are
  on the `stamp` timeline;
- the plots and delays, one entity per series with its key's `seq/<key>` timeline (so every message
  is in the recording with its seq), go less often than the scene (see `daemon.AvatarConfig`).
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
    """Rows waiting for one entity: of one message key, carrying its seq timeline, or (key None) of
    several keys, on the stamp timeline only."""

    entity: str
    key: str | None
    width: int  # floats per row
    transform: bool  # Transform3D rows (translation, quaternion, parent and child frame), else Scalars
    stamps_ns: list[int] = field(default_factory=list)
    seqs: list[int] = field(default_factory=list)
    values: list[float] = field(default_factory=list)
    parents: list[str] = field(default_factory=list)
    children: list[str] = field(default_factory=list)

    def columns(self) -> dict[rr.ComponentDescriptor, pa.Array]:
        if not self.transform:
            values = pa.array(self.values, pa.float64())
            return {SCALARS: pa.ListArray.from_arrays(_offsets(len(self.stamps_ns), self.width), values)}
        poses = np.array(self.values, dtype=np.float32).reshape(-1, TRANSFORM_WIDTH)
        return {
            TRANSLATION[0]: _fixed(TRANSLATION, pa.array(poses[:, :TRANSLATION_WIDTH].ravel())),
            QUATERNION[0]: _fixed(QUATERNION, pa.array(poses[:, TRANSLATION_WIDTH:].ravel())),
            PARENT_FRAME: _frames(tuple(self.parents)),
            CHILD_FRAME: _frames(tuple(self.children)),
        }


@dataclass(slots=True)
class Columns:
    """Rows gathered until `flush`; `oldest_ns` is when the oldest waiting row came (monotonic ns)."""

    rec: rr.RecordingStream
    pending: dict[str, EntityRows] = field(default_factory=dict)
    oldest_ns: int | None = None
    rows: int = 0

    def _rows(self, entity: str, key: str | None, width: int, transform: bool, now_ns: int) -> EntityRows:
        rows = self.pending.get(entity)
        if rows is None or (rows.key, rows.width, rows.transform) != (key, width, transform):
            if rows is not None:
                self._send(rows)  # a different shape on the same entity: what waits goes first
            rows = self.pending[entity] = EntityRows(entity, key, width, transform)
        if self.oldest_ns is None:
            self.oldest_ns = now_ns
        self.rows += 1
        return rows

    def scalars(
        self, entity: str, key: str, stamp_ns: int, seq: int, values: Sequence[float], now_ns: int
    ) -> None:
        rows = self._rows(entity, key, len(values), False, now_ns)
        rows.stamps_ns.append(stamp_ns)
        rows.seqs.append(seq)
        rows.values.extend(values)

    def transform(
        self, entity: str, stamp_ns: int, pose: Sequence[float], frames: tuple[str, str], now_ns: int
    ) -> None:
        """`pose`: translation (m) then quaternion [x, y, z, w] of `frames`' child in its parent.
        Rows of any key and any named frames share one entity (one row each, the stamp timeline)."""
        rows = self._rows(entity, None, TRANSFORM_WIDTH, True, now_ns)
        rows.stamps_ns.append(stamp_ns)
        rows.values.extend(pose)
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
        timelines = {STAMP_TIMELINE: pa.array(rows.stamps_ns, pa.timestamp("ns"))}
        if rows.key is not None:
            timelines[seq_timeline(rows.key)] = pa.array(rows.seqs, pa.int64())
        bindings.send_arrow_chunk(rows.entity, timelines, rows.columns(), self.rec.to_native())
