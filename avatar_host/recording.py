"""Reads the avatar's Rerun recordings back (for the demo summary, tests and offline analysis).

Every state message is logged at its publisher's stamp on the `stamp` timeline and at its header
seq on its key's own `seq/<key>` timeline, so lost messages can be counted from the file alone
(`read_seqs`, `sequence_gaps`). A file whose writer was killed mid-write still reads: everything
before the torn last message is returned (`readable_rrd`).
"""

from __future__ import annotations

import struct
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray
from rerun.chunk import Chunk, RrdReader

STAMP_TIMELINE = "stamp"
CHILD_FRAME_COLUMN = "Transform3D:child_frame"
SEQ_TIMELINE_PREFIX = "seq/"
# The .rrd framing (Rerun 0.41): a 12-byte stream header ("RRF2", version, options), then messages,
# each a 16-byte header (kind: u64 LE, payload length: u64 LE) and its payload; a cleanly closed
# file ends with an end-of-stream message (kind 0) and a footer.
RRD_MAGIC = b"RRF2"
RRD_STREAM_HEADER_BYTES = 12
RRD_MESSAGE_HEADER = struct.Struct("<QQ")
RRD_END_OF_STREAM_KIND = 0
COPY_BLOCK_BYTES = 1 << 20
# The avatar writes no footer (see daemon.open_recording) and a killed writer leaves none: a stream
# read needs none, so Rerun's warnings about it say nothing here.
_NO_FOOTER_WARNINGS = (".*no footer/manifest.*", "RRD file has no footer")


def delay_entity(key: str) -> str:
    return f"delay_ms/{key}"


def seq_timeline(key: str) -> str:
    """The timeline on which each message of `key` is logged at its header seq."""
    return f"{SEQ_TIMELINE_PREFIX}{key}"


def complete_rrd_bytes(path: Path) -> int:
    """How many leading bytes of `path` hold complete messages: the whole file when it is intact
    (it ends on a message boundary or holds the end-of-stream message), less when its writer was
    killed in the middle of a message. A file that is not an .rrd counts as intact (the reader
    then says what is wrong with it)."""
    size_bytes = path.stat().st_size
    with path.open("rb") as file:
        if file.read(len(RRD_MAGIC)) != RRD_MAGIC:
            return size_bytes
        offset = RRD_STREAM_HEADER_BYTES
        while offset < size_bytes:
            if offset + RRD_MESSAGE_HEADER.size > size_bytes:
                return offset  # torn inside a message header
            file.seek(offset)
            kind, payload_bytes = RRD_MESSAGE_HEADER.unpack(file.read(RRD_MESSAGE_HEADER.size))
            end = offset + RRD_MESSAGE_HEADER.size + payload_bytes
            if end > size_bytes:
                return offset  # torn inside a payload
            if kind == RRD_END_OF_STREAM_KIND:
                return size_bytes  # closed cleanly: the footer follows
            offset = end
    return size_bytes


def _copy_prefix(source: BinaryIO, target: BinaryIO, count_bytes: int) -> None:
    remaining = count_bytes
    while remaining > 0 and (block := source.read(min(remaining, COPY_BLOCK_BYTES))):
        target.write(block)
        remaining -= len(block)


@contextmanager
def readable_rrd(path: Path) -> Iterator[Path]:
    """`path` itself, or, when its writer was killed mid-message, a temporary copy of everything
    before the torn message (the original file is never changed)."""
    complete_bytes = complete_rrd_bytes(path)
    if complete_bytes == path.stat().st_size:
        yield path
        return
    with tempfile.TemporaryDirectory(prefix="rrd-prefix-") as folder:
        copy = Path(folder) / path.name
        with path.open("rb") as source, copy.open("wb") as target:
            _copy_prefix(source, target, complete_bytes)
        yield copy


def open_rrd(path: Path) -> RrdReader:
    """An RrdReader that does not warn about a missing footer."""
    with warnings.catch_warnings():
        for message in _NO_FOOTER_WARNINGS:
            warnings.filterwarnings("ignore", message=message)
        return RrdReader(path)


def stream_chunks(path: Path, content: str | None = None) -> Iterator[Chunk]:
    """The recording's chunks (those matching `content`, an entity path filter, if given), from a
    file that may have been cut off mid-write."""
    with readable_rrd(path) as readable:
        reader = open_rrd(readable)
        if not reader.recordings():
            return  # killed before its first recorded message: the blueprint, at most
        stream = reader.stream()
        yield from stream if content is None else stream.filter(content=content)


def _rows_of_frame(batch: pa.RecordBatch, child_frame: str | None) -> NDArray[np.bool_]:
    """Which rows of the batch set `child_frame` (all rows when it is None)."""
    if child_frame is None:
        return np.ones(batch.num_rows, dtype=bool)
    if CHILD_FRAME_COLUMN not in batch.schema.names:
        return np.zeros(batch.num_rows, dtype=bool)
    frames = batch.column(CHILD_FRAME_COLUMN).to_pylist()
    return np.array([row == [child_frame] for row in frames], dtype=bool)


def _columns(
    path: Path, entity: str, columns: tuple[str, ...], child_frame: str | None = None
) -> tuple[NDArray[np.int64], list[NDArray[np.float64]]]:
    stamps: list[NDArray[np.int64]] = []
    values: list[list[NDArray[np.float64]]] = [[] for _ in columns]
    for chunk in stream_chunks(path, entity):
        batch = chunk.to_record_batch()
        if not all(name in batch.schema.names for name in columns):
            continue
        rows_kept = _rows_of_frame(batch, child_frame)
        if not rows_kept.any():
            continue  # rows of other frames only
        stamps.append(batch.column(STAMP_TIMELINE).cast(pa.int64()).to_numpy()[rows_kept])
        for index, name in enumerate(columns):
            rows = [row for row, kept in zip(batch.column(name).to_pylist(), rows_kept, strict=True) if kept]
            values[index].append(np.array(rows, dtype=np.float64).reshape(len(rows), -1))
    if not stamps:
        return np.zeros(0, dtype=np.int64), [np.zeros((0, 0)) for _ in columns]
    order = np.argsort(np.concatenate(stamps), kind="stable")
    return np.concatenate(stamps)[order], [np.concatenate(v, axis=0)[order] for v in values]


def read_transforms(
    path: Path, entity: str, child_frame: str | None = None
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Stamps (ns), translations (Nx3, m) and quaternions (Nx4, [x,y,z,w]) logged on `entity`
    (only those of `child_frame`, if given: an entity may hold several named frames' transforms)."""
    stamps, (translations, quaternions) = _columns(
        path, entity, ("Transform3D:translation", "Transform3D:quaternion"), child_frame
    )
    return stamps, translations.reshape(-1, 3), quaternions.reshape(-1, 4)


def read_scalars(path: Path, entity: str) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Stamps (ns) and values (NxK) of the Scalars logged on `entity`."""
    stamps, (values,) = _columns(path, entity, ("Scalars:scalars",))
    return stamps, values.reshape(len(stamps), -1)


def read_events(path: Path, entity: str = "/events") -> list[tuple[int, str]]:
    """(stamp ns, text) of every TextLog on `entity` (the avatar's events), in stamp order."""
    events: list[tuple[int, str]] = []
    for chunk in stream_chunks(path, entity):
        batch = chunk.to_record_batch()
        if "TextLog:text" not in batch.schema.names:
            continue
        stamps = batch.column(STAMP_TIMELINE).cast(pa.int64()).to_pylist()
        texts = batch.column("TextLog:text").to_pylist()
        events.extend((int(stamp), str(text[0])) for stamp, text in zip(stamps, texts, strict=True))
    return sorted(events)


def _stamped_seqs(chunk: Chunk) -> Iterator[tuple[str, NDArray[np.int64]]]:
    """(key, Nx2 array of [stamp_ns, seq]) for each seq timeline on the chunk's rows."""
    timelines = [name for name in chunk.timeline_names if name.startswith(SEQ_TIMELINE_PREFIX)]
    if not timelines or STAMP_TIMELINE not in chunk.timeline_names:
        return
    batch = chunk.to_record_batch()
    stamps_ns = batch.column(STAMP_TIMELINE).cast(pa.int64()).to_numpy(zero_copy_only=False)
    for timeline in timelines:
        seqs = batch.column(timeline).cast(pa.int64()).to_numpy(zero_copy_only=False)
        yield timeline.removeprefix(SEQ_TIMELINE_PREFIX), np.column_stack((stamps_ns, seqs))


def read_stamped_seqs(path: Path) -> dict[str, NDArray[np.int64]]:
    """Per key, an Nx2 array of [stamp_ns, seq] for every message of it in the recording, in
    publish-stamp order. A message logs several rows (a transform, plots, its delay), all at its
    stamp and seq: each (stamp, seq) pair counts once."""
    pairs: dict[str, list[NDArray[np.int64]]] = {}
    for chunk in stream_chunks(path):
        for key, stamped in _stamped_seqs(chunk):
            pairs.setdefault(key, []).append(stamped)
    return {key: np.unique(np.concatenate(parts), axis=0) for key, parts in sorted(pairs.items())}


def read_seqs(path: Path) -> dict[str, NDArray[np.int64]]:
    """Per key, the header seq of every message of it in the recording, in publish-stamp order."""
    return {key: stamped[:, 1].copy() for key, stamped in read_stamped_seqs(path).items()}


def sequence_gaps(seqs: NDArray[np.int64]) -> int:
    """How many messages are missing from seqs in publish order: a step of n > 1 misses n - 1.
    A seq that does not increase starts a new publisher's run (a restarted sim), not a gap."""
    steps = np.diff(seqs)
    return int(np.sum(steps[steps > 1] - 1))


def gaps_per_key(seqs_by_key: Mapping[str, NDArray[np.int64]]) -> dict[str, int]:
    return {key: sequence_gaps(seqs) for key, seqs in seqs_by_key.items()}
