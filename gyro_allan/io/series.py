"""Load rate samples from CSV/TXT, .npy and .npz files.

Only parsing lives here; units are converted by the caller, once.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gyro_allan.errors import InputError

_SPLIT = re.compile(r"[,;\s]+")


@dataclass(frozen=True)
class Series:
    """Samples of one channel and what the file said about them."""

    values: np.ndarray
    sample_rate_hz: float | None
    source: str


def _pick_column(data: np.ndarray, column: str | int | None, names: list[str] | None,
                 where: str) -> np.ndarray:
    if data.ndim == 1:
        if column not in (None, 0, "0"):
            raise InputError(f"{where} has one column, --column {column} does not exist — drop --column")
        return data
    if data.ndim != 2:
        raise InputError(f"{where} holds a {data.ndim}-D array — give a 1-D or 2-D array")
    ncol = data.shape[1]
    if column is None:
        if ncol == 1:
            return data[:, 0]
        hint = f" ({', '.join(names)})" if names else ""
        raise InputError(f"{where} has {ncol} columns{hint} — pick one with --column K (0-based) or a header name")
    if isinstance(column, str) and not column.lstrip("-").isdigit():
        if not names or column not in names:
            known = ", ".join(names) if names else "none (the file has no header)"
            raise InputError(f"column {column!r} is not in {where}; header names: {known}")
        return data[:, names.index(column)]
    k = int(column)
    if not 0 <= k < ncol:
        raise InputError(f"--column {k} is out of range: {where} has columns 0..{ncol - 1}")
    return data[:, k]


def _load_text(path: Path, column: str | int | None) -> Series:
    header: list[str] | None = None
    rows: list[list[str]] = []
    first_line = 0
    with path.open("r", encoding="utf-8", errors="replace") as fh:
        for lineno, raw in enumerate(fh, start=1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            tokens = [t for t in _SPLIT.split(line) if t]
            if header is None and not rows:
                try:
                    [float(t) for t in tokens]
                except ValueError:
                    header = tokens
                    continue
                first_line = lineno
            rows.append(tokens)
            if len(rows) == 1 and not first_line:
                first_line = lineno
    if not rows:
        raise InputError(f"{path} holds no numeric rows — give one sample per line")
    ncol = len(rows[0])
    try:
        data = np.array(rows, dtype=np.float64)
    except ValueError:
        for i, r in enumerate(rows):
            if len(r) != ncol:
                raise InputError(f"{path}: data row {i + 1} has {len(r)} cells, the first has {ncol} — "
                                 "make every row the same width") from None
            for j, t in enumerate(r):
                try:
                    float(t)
                except ValueError:
                    raise InputError(f"{path}: data row {i + 1}, column {j} holds {t!r}, not a number — "
                                     "fix or comment out that line with #") from None
        raise
    if data.ndim == 2 and data.shape[1] == 1:
        data = data[:, 0]
    return Series(_pick_column(data, column, header, str(path)), None, str(path))


def load_series(path: str | Path, column: str | int | None = None, key: str | None = None) -> Series:
    """Read one channel of samples.

    Args:
        path: ``.csv``/``.txt`` (numeric columns, ``#`` comments, optional header),
            ``.npy`` or ``.npz``.
        column: 0-based column index or header name, for multi-column data.
        key: array name inside an ``.npz``; an ``fs_hz`` array there gives the rate.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"input file {p} does not exist — check the path")
    if p.is_dir():
        raise InputError(f"input {p} is a directory — give a file (rosbag directories need --topic)")
    suffix = p.suffix.lower()
    if suffix == ".npy":
        try:
            data = np.load(p, allow_pickle=False)
        except ValueError as exc:
            raise InputError(f"{p} is not a readable .npy file ({exc}) — re-save it with numpy.save") from None
        return Series(_pick_column(data, column, None, str(p)), None, str(p))
    if suffix == ".npz":
        try:
            archive = np.load(p, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise InputError(f"{p} is not a readable .npz file ({exc}) — re-save it with numpy.savez") from None
        with archive:
            keys = list(archive.keys())
            rate = float(archive["fs_hz"]) if "fs_hz" in keys else None
            arrays = [k for k in keys if archive[k].ndim >= 1 and archive[k].size > 1]
            if key is None:
                if len(arrays) != 1:
                    raise InputError(f"{p} holds arrays {', '.join(arrays)} — pick one with --key NAME")
                key = arrays[0]
            if key not in keys:
                raise InputError(f"--key {key!r} is not in {p}; it holds {', '.join(keys)}")
            data = archive[key]
        return Series(_pick_column(data, column, None, f"{p}[{key}]"), rate, f"{p}[{key}]")
    return _load_text(p, column)
