"""`boxfish export`: a recording as one CSV per stream, for spreadsheets and scripts that do not read MCAP.

The columns are documented in README.md ("Output files"): log_time_ns, publish_time_ns, then the
message's fields, nested ones dotted (a.0); Imu batches are exploded to one row per raw sample. Floats
are written in round-trip form (repr), so a CSV value reads back as the very double that was sent.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from groundstation import protocol
from groundstation.recording.codec import OCTETS
from groundstation.recording.reader import RecordedMessage, read_messages

if TYPE_CHECKING:
    from _csv import Writer

Row = dict[str, object]  # one CSV row: column -> value (a decoded field)

_AXES = ("x", "y", "z")
_IMU_ARRAYS = ("gyro", "accel", "gyro_bias")


def _flatten(prefix: str, value: object, out: Row) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _flatten(f"{prefix}.{i}" if prefix else str(i), v, out)
    else:
        out[prefix or "value"] = value


def _imu_rows(imu: protocol.Imu) -> list[Row]:
    """One row per raw sample of an Imu batch: i, t = t0 + i dt, gyro_x.., accel_x.., gyro_bias_x.."""
    base: Row = {k: getattr(imu, k) for k in imu.__struct_fields__ if k not in _IMU_ARRAYS}  # in field order
    bias = imu.gyro_bias
    rows = []
    for i, (g, a) in enumerate(zip(imu.gyro, imu.accel, strict=True)):
        row = {**base, "i": i, "t": imu.t0 + i * imu.dt}
        row.update({f"gyro_{ax}": g[j] for j, ax in enumerate(_AXES)})
        row.update({f"accel_{ax}": a[j] for j, ax in enumerate(_AXES)})
        row.update({f"gyro_bias_{ax}": (None if bias is None else bias[j]) for j, ax in enumerate(_AXES)})
        rows.append(row)
    return rows


def _rows(m: RecordedMessage) -> list[Row]:
    """CSV rows of one message: Imu batches give one row per raw sample, everything else one row."""
    if m.encoding == OCTETS:
        return [{"payload_hex": m.data.hex()}]
    if m.cls is protocol.Imu:
        imu = m.message()
        if isinstance(imu, protocol.Imu):
            return _imu_rows(imu)
    obj = m.obj()
    row: Row = {}
    _flatten("", obj, row)
    return [row]


def _csv_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)  # the shortest text that reads back as the same double
    if v is None:
        return ""
    return str(v)


def stream_filename(topic: str) -> str:
    """boxfish/boxfish1/tel/state -> boxfish1_tel_state.csv"""
    parts = topic.strip("/").split("/")
    if parts and parts[0] == protocol.ROOT and len(parts) > 1:
        parts = parts[1:]
    return "_".join(p.replace("*", "any") for p in parts) + ".csv"


def _columns(path: str | Path) -> dict[str, dict[str, None]]:
    """Per stream, the union of its rows' columns in first-seen order (an ordered set)."""
    columns: dict[str, dict[str, None]] = {}
    for m in read_messages(path):
        cols = columns.setdefault(m.topic, {})
        for row in _rows(m):
            for k in row:
                cols.setdefault(k, None)
    return columns


def export_csv(path: str | Path, out_dir: str | Path) -> dict[str, Path]:
    """One CSV per stream (key expression). Columns: log_time_ns, publish_time_ns, then the message's
    fields (nested ones dotted: a.0); Imu batches are exploded to one row per raw sample (columns i,
    t = t0 + i dt, gyro_x.., accel_x..). Floats are written in round-trip form (repr).

    ValueError for a file that is not a finished recording (groundstation.recording.reader)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    columns = _columns(path)  # pass 1; pass 2 writes
    files: dict[str, Path] = {}
    handles: dict[str, TextIO] = {}
    writers: dict[str, Writer] = {}
    try:
        for topic, cols in columns.items():
            p = out / stream_filename(topic)
            handles[topic] = open(p, "w", newline="")  # noqa: SIM115 - closed below
            writers[topic] = csv.writer(handles[topic])
            writers[topic].writerow(["log_time_ns", "publish_time_ns", *cols])
            files[topic] = p
        for m in read_messages(path):
            w, cols = writers[m.topic], columns[m.topic]
            for row in _rows(m):
                w.writerow([m.log_time, m.publish_time, *(_csv_value(row.get(c)) for c in cols)])
    finally:
        for h in handles.values():
            h.close()
    return files
