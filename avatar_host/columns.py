"""The state streams logged as columns: rows gathered per entity, sent as one chunk per entity.

`rec.log` costs ≈ 60 µs a row (building the archetype in Python), so a pose and a joints message
(nine rows) cost about half a millisecond. Here each row is a few floats appended to a list, and a
flush sends each entity's rows with one `rr.send_columns` call built straight from arrays, with the
`stamp` and `seq/<key>` time columns of every row. `send_columns` bypasses Rerun's batcher: what is
flushed goes to the sinks at once, so the flush cadence (the avatar's window) is the added delay.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun_bindings as bindings
from numpy.typing import NDArray

from avatar_host.recording import STAMP_TIMELINE, seq_timeline

TRANSLATION_WIDTH = 3
QUATERNION_WIDTH = 4
TRANSFORM_WIDTH = TRANSLATION_WIDTH + QUATERNION_WIDTH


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
TRANSLATION = "Transform3D:translation"
QUATERNION = "Transform3D:quaternion"
PARENT_FRAME = "Transform3D:parent_frame"
CHILD_FRAME = "Transform3D:child_frame"
SCALARS = "Scalars:scalars"


def _unit_rows(values: pa.Array) -> pa.Array:
    """One value per row (a send_columns component column holds a list per row)."""
    return pa.ListArray.from_arrays(pa.array(np.arange(len(values) + 1, dtype=np.int32)), values)


def _fixed(component: str, values: NDArray[np.float64]) -> pa.Array:
    """One fixed-size value (a translation, a quaternion) per logged row."""
    _, item_type = _COMPONENTS[component]
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).ravel(), pa.float32())
    return _unit_rows(pa.FixedSizeListArray.from_arrays(flat, type=item_type))


@dataclass(slots=True)
class EntityRows:
    """Rows waiting for one entity, all of one message key (so all carry its seq timeline)."""

    entity: str
    key: str
    width: int  # floats per row
    transform: bool  # Transform3D rows (translation, quaternion), else Scalars rows
    framed: bool = False  # transforms with parent and child frames
    stamps_ns: list[int] = field(default_factory=list)
    seqs: list[int] = field(default_factory=list)
    values: list[float] = field(default_factory=list)
    frames: list[str] = field(default_factory=list)  # parent, child per row when framed

    def columns(self) -> dict[rr.ComponentDescriptor, pa.Array]:
        if not self.transform:
            return self._scalar_columns()
        values = np.array(self.values, dtype=np.float64).reshape(len(self.stamps_ns), TRANSFORM_WIDTH)
        columns = {
            _COMPONENTS[TRANSLATION][0]: _fixed(TRANSLATION, values[:, :TRANSLATION_WIDTH]),
            _COMPONENTS[QUATERNION][0]: _fixed(QUATERNION, values[:, TRANSLATION_WIDTH:]),
        }
        if self.framed:
            columns[_COMPONENTS[PARENT_FRAME][0]] = _unit_rows(pa.array(self.frames[0::2], pa.utf8()))
            columns[_COMPONENTS[CHILD_FRAME][0]] = _unit_rows(pa.array(self.frames[1::2], pa.utf8()))
        return columns

    def _scalar_columns(self) -> dict[rr.ComponentDescriptor, pa.Array]:
        offsets = pa.array(np.arange(0, len(self.values) + 1, self.width, dtype=np.int32))
        values = pa.ListArray.from_arrays(offsets, pa.array(self.values, pa.float64()))
        return {_COMPONENTS[SCALARS][0]: values}


@dataclass(slots=True)
class Columns:
    """Rows gathered until `flush`; `oldest_ns` is when the oldest waiting row came (monotonic ns)."""

    rec: rr.RecordingStream
    pending: dict[str, EntityRows] = field(default_factory=dict)
    oldest_ns: int | None = None
    rows: int = 0

    def _rows(self, entity: str, key: str, width: int, framed: bool | None, now_ns: int) -> EntityRows:
        """The entity's waiting rows (`framed` None: Scalars rows)."""
        transform, has_frames = framed is not None, bool(framed)
        rows = self.pending.get(entity)
        if rows is None or (rows.key, rows.width, rows.transform, rows.framed) != (
            key,
            width,
            transform,
            has_frames,
        ):
            if rows is not None:
                self._send(rows)  # a different shape on the same entity: what waits goes first
            rows = self.pending[entity] = EntityRows(entity, key, width, transform, has_frames)
        if self.oldest_ns is None:
            self.oldest_ns = now_ns
        self.rows += 1
        return rows

    def scalars(
        self, entity: str, key: str, stamp_ns: int, seq: int, values: Sequence[float], now_ns: int
    ) -> None:
        rows = self._rows(entity, key, len(values), None, now_ns)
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
        """`pose`: translation (m) then quaternion [x, y, z, w]; `frames`: (parent, child)."""
        rows = self._rows(entity, key, TRANSFORM_WIDTH, frames is not None, now_ns)
        rows.stamps_ns.append(stamp_ns)
        rows.seqs.append(seq)
        rows.values.extend(pose)
        if frames is not None:
            rows.frames.extend(frames)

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
        """What rr.send_columns does, less its per-call Python (≈ 40 µs for the time columns alone)."""
        timelines = {
            STAMP_TIMELINE: pa.array(rows.stamps_ns, pa.timestamp("ns")),
            seq_timeline(rows.key): pa.array(rows.seqs, pa.int64()),
        }
        bindings.send_arrow_chunk(rows.entity, timelines, rows.columns(), self.rec.to_native())
