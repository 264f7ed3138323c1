"""Load rate samples from CSV/TXT, .npy and .npz files.

Only parsing lives here; units are converted by the caller, once. A text file's time
column, named so in its header (``time``, ``t``, ``timestamp``, ``stamp``, ROS's ``%time``
and ``field.header.stamp``, with an optional unit: ``time_s``, ``t [ms]``, ``stamp_ns``),
is read beside the samples as stamps in ns: the caller takes the sample rate and the gaps
from it (io.timing) and checks a given --rate against it.
"""

from __future__ import annotations

import gzip
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gyro_allan.errors import InputError



@dataclass(frozen=True)
class Series:
    """Samples of one channel and what the file said about them."""

    values: np.ndarray
    sample_rate_hz: float | None
    source: str
    #: the time column's stamps, ns (None: the file has none)
    stamp_ns: np.ndarray | None = None
    #: the time column's header name and the unit it was read in, e.g. "time_s (s)"
    time_column: str | None = None


def _pick_column(data: np.ndarray, column: str | int | None, names: list[str] | None,
                 where: str) -> np.ndarray:
    if np.iscomplexobj(data):
        raise InputError(f"{where} holds complex numbers — give real rate samples (the imaginary part "
                         f"would be dropped)")
    if not (np.issubdtype(data.dtype, np.number) or data.dtype == bool):
        raise InputError(f"{where} holds {data.dtype} values, not numbers — give rate samples")
    if data.ndim == 1:
        if column not in (None, 0, "0"):
            raise InputError(f"{where} has one column, --column {column} does not exist — drop --column")
        return data
    if data.ndim != 2:
        raise InputError(f"{where} holds a {data.ndim}-D array — give a 1-D or 2-D array")
    return data[:, _column_index(column, names, data.shape[1], where)]


#: text sample files (also gzip-compressed, ``.csv.gz``); any other suffix is refused by name
TEXT_SUFFIXES = (".csv", ".txt", ".tsv", ".dat")
_DECIMAL_COMMA = re.compile(r"^[+-]?(\d+,\d*|,\d+)([eE][+-]?\d+)?$")

#: a time column's header: a name, then an optional unit (time_s, "t [ms]", "Time (s)", stamp_ns)
_TIME_HEADER = re.compile(r"(?P<name>%time|t|time|times|timestamps?|time_stamps?|stamps?|(?:field\.)?header\.stamp)"
                          r"(?:\s*[_\-.]?\s*[(\[]?\s*(?P<unit>s|sec|ms|us|µs|ns)\s*[)\]]?)?")
_NS_PER_UNIT = {"s": 10**9, "ms": 10**6, "us": 10**3, "ns": 1}
#: a message's header stamp, as rostopic echo -p names it (the analysis of bags takes these too)
_HEADER_STAMP_NAMES = ("header.stamp", "field.header.stamp")
#: a unit-less time column is seconds, but ROS's (rostopic echo -p: receive time and header stamp) are ns
_ROS_NS_NAMES = ("%time", *_HEADER_STAMP_NAMES)


def _time_unit(header: str) -> str | None:
    """The unit of a time column's header name ('s', 'ms', 'us', 'ns'), or None when the
    header does not name a time column."""
    m = _TIME_HEADER.fullmatch(header.strip().lower())
    if m is None:
        return None
    unit = m.group("unit")
    if unit is None:
        return "ns" if m.group("name") in _ROS_NS_NAMES else "s"
    return {"sec": "s", "µs": "us"}.get(unit, unit)


def _time_column(header: list[str]) -> int | None:
    """Index of the header's time column: a header stamp before any other (a ROS CSV has the
    receive time %time too; the analysis of bags also takes header stamps), else the first."""
    found = [i for i, h in enumerate(header) if _time_unit(h) is not None]
    stamps = [i for i in found if header[i].strip().lower() in _HEADER_STAMP_NAMES]
    return (stamps or found or [None])[0]


def _stamps_ns(cells: list[str], unit: str, number, where: str, lines: list[tuple[int, str]]) -> np.ndarray:
    """A time column's cells as int64 ns: integers exactly (ROS ns stamps exceed float's 53
    bits), decimals rounded to the ns."""
    per = _NS_PER_UNIT[unit]
    out = np.empty(len(cells), np.int64)
    for i, c in enumerate(cells):
        text = number(c)
        try:
            try:
                out[i] = int(text) * per
            except ValueError:
                out[i] = round(float(text) * per)
        except ValueError:
            raise InputError(f"{where}: line {lines[i][0]}, time column holds {c!r}, not a time — fix the "
                             f"cell or comment the line out with #") from None
        except OverflowError:
            raise InputError(f"{where}: line {lines[i][0]}, time {c!r} read in {unit} is beyond what int64 ns "
                             f"hold — name the column's unit in its header (e.g. stamp_ns)") from None
    return out


def _read_text(path: Path) -> str:
    """The file as text: gunzipped when it ends in .gz, UTF-8 with an optional BOM (stripped)."""
    try:
        raw = gzip.decompress(path.read_bytes()) if path.suffix.lower() == ".gz" else path.read_bytes()
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise InputError(f"{path} is not a readable gzip file ({exc}) — give a .csv.gz written by gzip") from None
    if b"\0" in raw[:65536]:
        raise InputError(f"{path} holds binary data (a NUL byte), not text — give a CSV/TXT, .npy or .npz")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path} is not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}) — "
                         f"save it as UTF-8 CSV, or give .npy/.npz") from None


def _delimiter(lines: list[str]) -> str | None:
    """';', tab or ',' when the first lines use it (cells may then be empty); None: whitespace."""
    head = lines[:20]
    for d in (";", "\t", ","):
        if any(d in ln for ln in head):
            return d
    return None


def _parses(cell: str, kind: type) -> bool:
    try:
        kind(cell)
    except ValueError:
        return False
    return True


def _is_number(cell: str) -> bool:
    return _parses(cell, float)


def _is_complex(cell: str) -> bool:
    """A complex number that is not a real one ('1+2j')."""
    return _parses(cell, complex) and not _is_number(cell)


def _load_text(path: Path, column: str | int | None) -> Series:
    """One column of a delimited text file.

    The delimiter is ';', tab or ',' (empty cells stay empty and are refused where they are
    read, never collapsed into the next column) or else whitespace. With ';' or tab, a
    decimal comma (``0,003456``) is read as a decimal point. A first row with a non-number is
    the header. Only the chosen column has to be numeric: text columns elsewhere are allowed.
    """
    lines = []
    for lineno, raw in enumerate(_read_text(path).splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if line:
            lines.append((lineno, line))
    if not lines:
        raise InputError(f"{path} holds no rows — give one sample per line")
    delim = _delimiter([ln for _, ln in lines])
    rows = [([c.strip() for c in ln.split(delim)] if delim else ln.split()) for _, ln in lines]
    decimal_comma = delim in (";", "\t") and any(_DECIMAL_COMMA.match(c) for r in rows[:20] for c in r)

    def number(cell: str) -> str:
        return cell.replace(",", ".") if decimal_comma else cell

    header = None
    if not all(_is_number(number(c)) or _is_complex(c) or (delim and c == "") for c in rows[0]):
        header = rows[0]
        rows, lines = rows[1:], lines[1:]
    if not rows:
        raise InputError(f"{path} has a header but no data rows — give one sample per line")
    ncol = len(header) if header else len(rows[0])
    for (lineno, _), r in zip(lines, rows):
        if len(r) != ncol:
            what = "the header" if header else "the first row"
            raise InputError(f"{path}: line {lineno} has {len(r)} cells, {what} has {ncol} — "
                             f"make every row the same width")
    t = _time_column(header) if header else None
    # a time column and one other: that one holds the samples
    k = 1 - t if column is None and t is not None and ncol == 2 else _column_index(column, header, ncol, str(path))
    if t is not None and k == t:
        raise InputError(f"{path}: column {k} ({header[k]!r}) is the time column — pick a rate column with --column")
    cells = [r[k] for r in rows]
    values = np.empty(len(cells))
    for i, c in enumerate(cells):
        try:
            values[i] = float(number(c))
        except ValueError:
            lineno = lines[i][0]
            what = ("is empty" if c == "" else f"holds the complex number {c!r}, not a real rate sample"
                    if _is_complex(c) else f"holds {c!r}, not a number")
            name = f" ({header[k]!r})" if header else ""
            raise InputError(f"{path}: line {lineno}, column {k}{name} {what} — fix the cell, pick another "
                             f"--column, or comment the line out with #") from None
    if t is None:
        return Series(values, None, str(path))
    unit = _time_unit(header[t])
    stamps = _stamps_ns([r[t] for r in rows], unit, number, str(path), lines)
    return Series(values, None, str(path), stamps, f"{header[t].strip()} ({unit})")


def _column_index(column: str | int | None, names: list[str] | None, ncol: int, where: str) -> int:
    """The 0-based column chosen by --column (index or header name)."""
    if column is None:
        if ncol == 1:
            return 0
        hint = f" ({', '.join(names)})" if names else ""
        raise InputError(f"{where} has {ncol} columns{hint} — pick one with --column K (0-based) or a header name")
    if isinstance(column, str) and not column.lstrip("-").isdigit():
        if not names or column not in names:
            known = ", ".join(names) if names else "none (the file has no header)"
            raise InputError(f"column {column!r} is not in {where} — header names: {known}")
        return names.index(column)
    k = int(column)
    if not 0 <= k < ncol:
        raise InputError(f"--column {k} is out of range — {where} has columns 0..{ncol - 1}")
    return k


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
        except (ValueError, OSError, EOFError) as exc:
            raise InputError(f"{p} is not a readable .npy file ({exc}) — re-save it with numpy.save") from None
        return Series(_pick_column(data, column, None, str(p)), None, str(p))
    if suffix == ".npz":
        try:
            archive = np.load(p, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise InputError(f"{p} is not a readable .npz file ({exc}) — re-save it with numpy.savez") from None
        try:
            with archive:
                keys = list(archive.keys())
                rate = float(archive["fs_hz"]) if "fs_hz" in keys else None
                arrays = [k for k in keys if archive[k].ndim >= 1 and archive[k].size > 1]
                if key is None:
                    if not arrays:
                        raise InputError(f"{p} holds no array of samples (only {', '.join(keys) or 'nothing'}) — "
                                         f"save the samples with numpy.savez")
                    if len(arrays) != 1:
                        raise InputError(f"{p} holds arrays {', '.join(arrays)} — pick one with --key NAME")
                    key = arrays[0]
                if key not in keys:
                    raise InputError(f"--key {key!r} is not in {p} — it holds {', '.join(keys)}")
                data = archive[key]
        except (ValueError, OSError, TypeError) as exc:   # object arrays need pickle, which is refused
            raise InputError(f"{p} holds an array numpy cannot load without pickle ({exc}) — "
                             f"save plain numeric arrays with numpy.savez") from None
        return Series(_pick_column(data, column, None, f"{p}[{key}]"), rate, f"{p}[{key}]")
    name = p.name.lower()
    if any(name.endswith(t) or name.endswith(t + ".gz") for t in TEXT_SUFFIXES):
        return _load_text(p, column)
    raise InputError(f"{p}: unknown file type {''.join(p.suffixes) or '(no suffix)'} — give .csv, .txt, .tsv or "
                     f".dat (or .gz of them), .npy or .npz; a bag: .bag, .mcap, .db3 or a rosbag2 directory")
