"""Reads the avatar's Rerun recordings back (for the demo summary, tests and offline analysis)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray
from rerun.chunk import RrdReader

STAMP_TIMELINE = "stamp"


def _reader(path: Path) -> RrdReader:
    """The avatar writes its files without a footer (see daemon.open_recording); a stream read
    needs none, so Rerun's warning about it says nothing here."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        return RrdReader(path)


def _columns(
    path: Path, entity: str, columns: tuple[str, ...]
) -> tuple[NDArray[np.int64], list[NDArray[np.float64]]]:
    stamps: list[NDArray[np.int64]] = []
    values: list[list[NDArray[np.float64]]] = [[] for _ in columns]
    for chunk in _reader(path).stream().filter(content=entity):
        batch = chunk.to_record_batch()
        if not all(name in batch.schema.names for name in columns):
            continue
        stamps.append(batch.column(STAMP_TIMELINE).cast(pa.int64()).to_numpy())
        for index, name in enumerate(columns):
            rows = batch.column(name).to_pylist()
            values[index].append(np.array(rows, dtype=np.float64).reshape(len(rows), -1))
    if not stamps:
        return np.zeros(0, dtype=np.int64), [np.zeros((0, 0)) for _ in columns]
    order = np.argsort(np.concatenate(stamps), kind="stable")
    return np.concatenate(stamps)[order], [np.concatenate(v, axis=0)[order] for v in values]


def read_transforms(
    path: Path, entity: str
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Stamps (ns), translations (Nx3, m) and quaternions (Nx4, [x,y,z,w]) logged on `entity`."""
    stamps, (translations, quaternions) = _columns(
        path, entity, ("Transform3D:translation", "Transform3D:quaternion")
    )
    return stamps, translations.reshape(-1, 3), quaternions.reshape(-1, 4)


def read_scalars(path: Path, entity: str) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Stamps (ns) and values (NxK) of the Scalars logged on `entity`."""
    stamps, (values,) = _columns(path, entity, ("Scalars:scalars",))
    return stamps, values.reshape(len(stamps), -1)


def read_events(path: Path, entity: str = "/events") -> list[tuple[int, str]]:
    """(stamp ns, text) of every TextLog on `entity` (the avatar's events), in stamp order."""
    events: list[tuple[int, str]] = []
    for chunk in RrdReader(path).stream().filter(content=entity):
        batch = chunk.to_record_batch()
        if "TextLog:text" not in batch.schema.names:
            continue
        stamps = batch.column(STAMP_TIMELINE).cast(pa.int64()).to_pylist()
        texts = batch.column("TextLog:text").to_pylist()
        events.extend((int(stamp), str(text[0])) for stamp, text in zip(stamps, texts, strict=True))
    return sorted(events)
