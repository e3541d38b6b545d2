"""Convert the IMU files labs have into a northfinder MCAP log (docs/formats.md).

Formats (their columns and units: docs/formats.md): ``kalibr-csv`` (Kalibr's ``imu0.csv``,
instantaneous rates), ``psins-mat`` / ``psins-bin`` (PSINS ``imu = [wm(3) vm(3) t]``
increments, ``.mat`` or raw float rows), ``psins-imu`` (PSINS's text ``.imu``: a header with
the site and rate, then integer counts ``dtheta = count x arcsec``, ``dv = count x 1e-6 g s``)
and ``csv`` (any CSV with a column map; units stated, never guessed).

Increments become interval means ``dtheta/dt`` and ``dv/dt`` (conventions). With ``rate_hz``
the interval is ``1/rate_hz`` for every row and the stamps a regular grid from the first one
(after checking the time column agrees to half a sample); without it the intervals are the
time column's differences and the first row, whose interval is unknown, is dropped.
Stamps of 1e9 s or more after the epoch are kept as the log's absolute start; smaller
(relative) ones start at the writer's default epoch.
"""
from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from northfinder.factors.imu_log import GAP_FACTOR, ImuLog
from northfinder.factors.units import ARCSEC, DEG, G0
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.io.cdr import NS_PER_S
from northfinder.graph.io.validate import PHYSICAL_ACCEL_LIMIT, PHYSICAL_RATE_LIMIT, unusable_rows

__all__ = [
    "FORMATS",
    "ConvertError",
    "ConvertOptions",
    "convert_file",
    "parse_column_map",
    "read_foreign_table",
]

FORMATS = ("kalibr-csv", "psins-mat", "psins-bin", "psins-imu", "csv")
#: seconds per unit of a time column
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
#: gyro unit -> (SI factor, is an increment)
GYRO_UNITS = {"rad/s": (1.0, False), "deg/s": (DEG, False), "rad": (1.0, True),
              "deg": (DEG, True)}
#: accelerometer unit -> (SI factor, is an increment); "g" is standard gravity G0
ACCEL_UNITS = {"m/s^2": (1.0, False), "g": (G0, False), "m/s": (1.0, True)}
ENCODER_UNITS = {"rad": 1.0, "deg": DEG}
SAMPLE_KINDS = ("mean", "instantaneous")
COLUMN_KEYS = ("t", "gx", "gy", "gz", "ax", "ay", "az")
#: stamps at least this far after the UNIX epoch [s] are absolute times
ABSOLUTE_STAMP_S = 1e9


class ConvertError(NorthfinderError):
    """The input cannot be converted as asked (one line for the user)."""


@dataclass(frozen=True)
class ConvertOptions:
    """How to read an input file; see the module docstring and docs/formats.md.

    Attributes
    ----------
    fmt : str
        One of :data:`FORMATS`.
    rate_hz : float, optional
        Nominal sample rate [Hz] (increment formats: the sample interval).
    lat_deg, height_m : float, optional
        Site latitude [deg] and height [m] for the ``northfinder.site`` metadata.
    encoder_column : str, optional
        CSV column (header name) with the table angle ``theta``; needs ``encoder_unit``.
    encoder_unit : {"rad", "deg"}, optional
    columns : dict, optional
        ``csv`` only: our key (``t gx gy gz ax ay az``) -> the file's header name.
    time_unit, gyro_unit, accel_unit : str, optional
        ``csv`` only (required there): keys of ``TIME_UNITS``, ``GYRO_UNITS``, ``ACCEL_UNITS``.
    samples : {"mean", "instantaneous"}, optional
        ``csv`` with rates: what a rate sample is (required there); increments are means.
    bin_dtype : {"float64", "float32"}
        ``psins-bin`` element type.
    """

    fmt: str
    rate_hz: float | None = None
    lat_deg: float | None = None
    height_m: float | None = None
    encoder_column: str | None = None
    encoder_unit: str | None = None
    columns: dict[str, str] = field(default_factory=dict)
    time_unit: str | None = None
    gyro_unit: str | None = None
    accel_unit: str | None = None
    samples: str | None = None
    bin_dtype: str = "float64"

    def __post_init__(self) -> None:
        if self.fmt not in FORMATS:
            raise ConvertError(f"unknown --format {self.fmt!r}; choose one of {', '.join(FORMATS)}")
        if self.rate_hz is not None and not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ConvertError(f"--rate must be a positive number of Hz, got {self.rate_hz}")
        if self.lat_deg is not None and not (math.isfinite(self.lat_deg)
                                             and abs(self.lat_deg) <= 90.0):
            raise ConvertError(f"--lat {self.lat_deg} deg is outside [-90, 90]")
        if self.height_m is not None and not math.isfinite(self.height_m):
            raise ConvertError("--height must be a finite number of metres")
        if self.encoder_column is not None and self.encoder_unit is None:
            raise ConvertError("--encoder-column needs --encoder-unit rad|deg")
        for name, val, allowed in (("--encoder-unit", self.encoder_unit, ENCODER_UNITS),
                                   ("--time-unit", self.time_unit, TIME_UNITS),
                                   ("--gyro-unit", self.gyro_unit, GYRO_UNITS),
                                   ("--accel-unit", self.accel_unit, ACCEL_UNITS),
                                   ("--samples", self.samples, SAMPLE_KINDS)):
            if val is not None and val not in allowed:
                raise ConvertError(f"{name} {val!r} is not one of {', '.join(allowed)}")
        if self.bin_dtype not in ("float64", "float32"):
            raise ConvertError(f"--bin-dtype must be float64 or float32, got {self.bin_dtype!r}")
        if self.fmt == "csv":
            self._check_generic()
        elif self.columns or self.time_unit or self.gyro_unit or self.accel_unit or self.samples:
            raise ConvertError(f"--columns and the unit options are for --format csv; "
                               f"{self.fmt} fixes its columns and units")
        if self.fmt.startswith("psins") and self.encoder_column is not None:
            raise ConvertError("--encoder-column is for CSV formats; PSINS imu arrays have none")

    def _check_generic(self) -> None:
        missing = [k for k in COLUMN_KEYS if k not in self.columns]
        if missing:
            raise ConvertError(f"--columns lacks {', '.join(missing)} (needs t, gx, gy, gz, "
                               "ax, ay, az, e.g. --columns t=time,gx=wx,...)")
        for name, val in (("--time-unit", self.time_unit), ("--gyro-unit", self.gyro_unit),
                          ("--accel-unit", self.accel_unit)):
            if val is None:
                raise ConvertError(f"--format csv needs {name}: units are stated, never guessed")
        assert self.gyro_unit is not None and self.accel_unit is not None
        incs = (GYRO_UNITS[self.gyro_unit][1], ACCEL_UNITS[self.accel_unit][1])
        if not all(incs) and self.samples is None:
            raise ConvertError("--format csv with rate columns needs --samples mean|"
                               "instantaneous (interval means or instantaneous values?)")
        if any(incs) and self.samples == "instantaneous":
            raise ConvertError("increment columns are interval means; they cannot be mixed "
                               "with --samples instantaneous")


def parse_column_map(text: str) -> dict[str, str]:
    """``"t=time,gx=wx,..."`` -> ``{"t": "time", "gx": "wx", ...}`` (keys checked)."""
    out: dict[str, str] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, sep, name = item.partition("=")
        key, name = key.strip(), name.strip()
        if not sep or not name:
            raise ConvertError(f"--columns item {item!r} is not KEY=COLUMN")
        if key not in COLUMN_KEYS:
            raise ConvertError(f"--columns key {key!r} is not one of {', '.join(COLUMN_KEYS)}")
        if key in out:
            raise ConvertError(f"--columns names {key!r} twice")
        out[key] = name
    return out


# ----------------------------------------------------------------------------------------------
# readers
# ----------------------------------------------------------------------------------------------

def _read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    """Header names and data rows of a CSV file (comma, semicolon or tab separated).

    The header must name every column once: an empty or repeated name is refused, since
    columns are found by name (``csv``) and a repeated name hides which column is meant.
    """
    line = 1
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            head = fh.readline()
            if len(head) > csv.field_size_limit():
                raise csv.Error("field larger than field limit")
            try:
                dialect: Any = csv.Sniffer().sniff(head, delimiters=",;\t")
            except csv.Error:
                dialect = csv.excel
            header = [h.strip() for h in next(csv.reader([head], dialect), [])]
            rows = []
            reader = csv.reader(fh, dialect)
            for r in reader:
                line = reader.line_num + 1
                if r and any(c.strip() for c in r):
                    rows.append(r)
    except UnicodeDecodeError:
        raise ConvertError(f"{path.name} is not a text CSV file") from None
    except csv.Error as e:
        raise ConvertError(f"{path.name}: line {line} is not a CSV line of numbers ({e}); is "
                           "this an IMU CSV file?") from None
    if not header or not rows:
        raise ConvertError(f"{path.name}: no header line and data rows")
    empty = [j + 1 for j, h in enumerate(header) if not h]
    if empty:
        raise ConvertError(f"{path.name}: header column {empty[0]} has no name; name every "
                           "column in the header line (columns are matched by name)")
    seen: dict[str, int] = {}
    for j, h in enumerate(header):
        if h in seen:
            raise ConvertError(f"{path.name}: header name {h!r} is repeated (columns "
                               f"{seen[h] + 1} and {j + 1}); give each column its own name")
        seen[h] = j
    return header, rows


#: largest |ns stamp| that fits the log's int64 nanoseconds (about year 2262)
MAX_STAMP_NS = 2**63 - 1


def _column(header: list[str], rows: list[list[str]], name: str, path: Path,
            as_int: bool = False) -> np.ndarray:
    """One column by header name, as float64 (or exact int64 for ns stamps)."""
    try:
        j = header.index(name)
    except ValueError:
        raise ConvertError(f"{path.name} has no column {name!r}; columns: "
                           f"{', '.join(header)}") from None
    try:
        if as_int:
            vals = [int(r[j].strip()) for r in rows]
            big = next((k for k, v in enumerate(vals) if abs(v) > MAX_STAMP_NS), None)
            if big is not None:
                raise ConvertError(f"{path.name}: data row {big + 1} column {name!r} = "
                                   f"{rows[big][j].strip()[:30]} does not fit 64-bit nanoseconds "
                                   "(beyond the year 2262): not a time stamp in ns")
            return np.array(vals, np.int64)
        return np.array([float(r[j]) if r[j].strip() else np.nan for r in rows], np.float64)
    except (ValueError, IndexError):
        bad = next(k for k, r in enumerate(rows) if not _parses(r, j, as_int))
        raise ConvertError(f"{path.name}: data row {bad + 1} column {name!r} is not a number "
                           f"({','.join(rows[bad])[:60]!r})") from None


def _parses(row: list[str], j: int, as_int: bool) -> bool:
    try:
        (int if as_int else float)(row[j].strip())
        return True
    except (ValueError, IndexError):
        return False


def _kalibr(path: Path, opts: ConvertOptions) -> dict[str, Any]:
    header, rows = _read_csv(path)
    if len(header) < 7:
        raise ConvertError(f"{path.name}: a Kalibr imu0.csv has 7 columns (timestamp [ns], "
                           f"omega x/y/z [rad/s], alpha x/y/z [m/s^2]); found {len(header)}")
    ns = _column(header, rows, header[0], path, as_int=True)     # by position (names unique)
    vals = np.column_stack([_column(header, rows, h, path) for h in header[1:7]])
    return {"ns": ns, "omega": vals[:, :3], "f": vals[:, 3:], "g_inc": False, "a_inc": False,
            "interval_mean": False, "encoder": _encoder(header, rows, path, opts)}


def _encoder(header: list[str], rows: list[list[str]], path: Path,
             opts: ConvertOptions) -> np.ndarray | None:
    if opts.encoder_column is None:
        return None
    assert opts.encoder_unit is not None
    return _column(header, rows, opts.encoder_column, path) * ENCODER_UNITS[opts.encoder_unit]


def _generic(path: Path, opts: ConvertOptions) -> dict[str, Any]:
    header, rows = _read_csv(path)
    assert opts.time_unit and opts.gyro_unit and opts.accel_unit
    cols = {k: _column(header, rows, opts.columns[k], path, as_int=(k == "t"
                                                                     and opts.time_unit == "ns"))
            for k in COLUMN_KEYS}
    t = cols["t"]
    ns = t if opts.time_unit == "ns" else _float_stamps_ns(t * TIME_UNITS[opts.time_unit],
                                                           path.name, opts.columns["t"])
    gk, g_inc = GYRO_UNITS[opts.gyro_unit]
    ak, a_inc = ACCEL_UNITS[opts.accel_unit]
    omega = np.column_stack([cols[k] for k in ("gx", "gy", "gz")]) * gk
    f = np.column_stack([cols[k] for k in ("ax", "ay", "az")]) * ak
    return {"ns": np.asarray(ns, np.int64), "omega": omega, "f": f, "g_inc": g_inc,
            "a_inc": a_inc, "interval_mean": g_inc or a_inc or opts.samples == "mean",
            "encoder": _encoder(header, rows, path, opts)}


def _float_stamps_ns(t_s: np.ndarray, name: str, column: str) -> np.ndarray:
    """Stamps [s] as int64 ns; a NaN or a stamp beyond int64 ns is refused with its row."""
    with np.errstate(invalid="ignore", over="ignore"):
        bad = ~(np.abs(t_s) < MAX_STAMP_NS / NS_PER_S)
    if bad.any():
        k = int(np.argmax(bad))
        raise ConvertError(f"{name}: data row {k + 1} time {column!r} = {t_s[k]:.6g} s is empty "
                           "or beyond 64-bit nanoseconds (the year 2262): not a time stamp")
    return np.round(t_s * NS_PER_S).astype(np.int64)


def _mat_array(v: Any, name: str, var: str) -> np.ndarray:
    """A .mat variable as a real float64 array; anything else (complex, struct, cell, sparse,
    text, logical) is refused: its meaning as ``[wm vm t]`` is not known."""
    import scipy.sparse

    kind = ("a sparse matrix" if scipy.sparse.issparse(v)
            else None if isinstance(v, np.ndarray) else type(v).__name__)
    if kind is None:
        dk = v.dtype.kind
        kind = ("a complex array" if dk == "c" else "a struct" if v.dtype.names
                else "a cell array" if dk == "O" else "text" if dk in "US"
                else "a logical array" if dk == "b" else None if dk in "iuf" else str(v.dtype))
    if kind is not None:
        raise ConvertError(f"{name}: variable {var!r} is {kind}, not a real numeric N x 7 "
                           "array [wm vm t]; save imu as a plain double matrix")
    return np.asarray(v, np.float64)


def _psins_array(path: Path, opts: ConvertOptions) -> np.ndarray:
    """The PSINS ``imu`` array, shape (N, 6 or 7)."""
    if opts.fmt == "psins-mat":
        import scipy.io

        try:
            mat = scipy.io.loadmat(str(path))
        except (ValueError, OSError, TypeError, NotImplementedError, AttributeError,
                IndexError, KeyError, EOFError, MemoryError, scipy.io.matlab.MatReadError) as e:
            raise ConvertError(f"{path.name} is not a readable MATLAB .mat file "
                               f"({str(e).splitlines()[0] if str(e) else type(e).__name__}); "
                               "save it with MATLAB's save (-v7 or older)") from None
        if "imu" in mat:
            arr = _mat_array(mat["imu"], path.name, "imu")
        else:
            cands = [k for k, v in mat.items() if not k.startswith("__")
                     and isinstance(v, np.ndarray) and v.ndim == 2 and v.shape[1] == 7]
            if len(cands) != 1:
                names = ", ".join(k for k in mat if not k.startswith("__")) or "none"
                raise ConvertError(f"{path.name}: no variable 'imu' and {len(cands)} 7-column "
                                   f"arrays (variables: {names})")
            arr = _mat_array(mat[cands[0]], path.name, cands[0])
    else:
        dtype = np.dtype(opts.bin_dtype).newbyteorder("<")
        size = path.stat().st_size
        if size == 0 or size % (7 * dtype.itemsize):
            raise ConvertError(f"{path.name}: {size} bytes is not a whole number of 7-column "
                               f"{opts.bin_dtype} rows [wm vm t] ({size % (7 * dtype.itemsize)} "
                               "bytes left over: a cut file, or the wrong --bin-dtype?)")
        raw = np.fromfile(path, dtype=dtype)
        arr = raw.reshape(-1, 7).astype(np.float64)
    if arr.ndim != 2 or arr.shape[1] not in (6, 7):
        raise ConvertError(f"{path.name}: imu must be N x 7 [wm vm t] (or N x 6 with --rate), "
                           f"got shape {arr.shape}")
    return arr


def _psins(path: Path, opts: ConvertOptions) -> dict[str, Any]:
    arr = _psins_array(path, opts)
    if arr.shape[1] == 6:
        if opts.rate_hz is None:
            raise ConvertError(f"{path.name}: imu has no time column (6 columns): pass --rate HZ")
        t = np.arange(1, len(arr) + 1) / opts.rate_hz
    else:
        t = arr[:, 6]
    hint = " (float32 file? pass --bin-dtype float32)" if opts.fmt == "psins-bin" else ""
    if not np.all(np.isfinite(arr)):
        raise ConvertError(f"{path.name}: NaN or Inf in the imu array{hint}")
    return {"ns": _float_stamps_ns(t, path.name, "t"), "t_s": t, "omega": arr[:, :3],
            "f": arr[:, 3:6], "g_inc": True, "a_inc": True, "interval_mean": True,
            "encoder": None, "hint": hint}


#: the rows of a PSINS text ``.imu`` header: attitude + velocity, site + timing, count weights
_PSINS_TEXT_HEADER = ((6, "pitch roll yaw VE VN VU"), (6, "lat lon height t0 interval_ms g"),
                      (6, "gyro arcsec x3, accel ug*s x3"))


def _psins_text_rows(path: Path) -> tuple[list[np.ndarray], np.ndarray, int]:
    """The three header rows and the count rows (N, 6) of a PSINS text ``.imu``, and the file
    line number of the first count row."""
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except UnicodeDecodeError:
        raise ConvertError(f"{path.name} is not a PSINS text .imu file (not plain text); for a "
                           "binary [wm vm t] file use --format psins-bin") from None
    rows = [(i + 1, ln.split()) for i, ln in enumerate(lines)
            if ln.strip() and not ln.lstrip().startswith("%")]
    if len(rows) < 5:
        raise ConvertError(f"{path.name}: {len(rows)} data line(s); a PSINS text .imu has three "
                           "header rows and at least two rows of counts")
    head = []
    for (line, words), (n, what) in zip(rows[:3], _PSINS_TEXT_HEADER, strict=True):
        try:
            vals = np.array([float(w) for w in words], np.float64)
        except ValueError:
            vals = np.zeros(0)
        if len(vals) < n or not np.all(np.isfinite(vals[:n])):
            raise ConvertError(f"{path.name} line {line}: the header row '{what}' needs {n} "
                               "numbers")
        head.append(vals)
    widths = {len(w) for _, w in rows[3:]}
    if widths != {6}:
        bad = next(line for line, w in rows[3:] if len(w) != 6)
        raise ConvertError(f"{path.name} line {bad}: a count row needs 6 integers "
                           "(gx gy gz ax ay az)")
    try:
        counts = np.array([w for _, w in rows[3:]], dtype=np.int64)
    except (ValueError, OverflowError):
        bad = next(line for line, w in rows[3:] if not all(x.lstrip("+-").isdigit() for x in w))
        raise ConvertError(f"{path.name} line {bad}: counts must be integers") from None
    return head, counts.astype(np.float64), rows[3][0]


def _psins_text(path: Path, opts: ConvertOptions) -> dict[str, Any]:
    head, counts, _ = _psins_text_rows(path)
    interval_s, g = head[1][4] / 1000.0, head[1][5]
    if not (interval_s > 0 and 1.0 < g < 100.0):
        raise ConvertError(f"{path.name}: header interval {head[1][4]:g} ms and g {g:g} m/s^2 "
                           "must be positive (g in m/s^2)")
    if not np.all(head[2][:6] > 0):
        raise ConvertError(f"{path.name}: the count weights (third header row) must be > 0")
    dt = 1.0 / opts.rate_hz if opts.rate_hz is not None else interval_s
    t = head[1][3] + dt * np.arange(1, len(counts) + 1)
    return {"ns": _float_stamps_ns(t, path.name, "t"), "t_s": t,
            "omega": counts[:, :3] * (head[2][:3] * ARCSEC),
            "f": counts[:, 3:6] * (head[2][3:6] * 1e-6 * g),
            "g_inc": True, "a_inc": True, "interval_mean": True, "encoder": None,
            "rate_hz": 1.0 / dt, "lat_deg": float(head[1][0]), "height_m": float(head[1][2])}


_READERS = {"kalibr-csv": _kalibr, "psins-mat": _psins, "psins-bin": _psins,
            "psins-imu": _psins_text, "csv": _generic}


# ----------------------------------------------------------------------------------------------
# to the log
# ----------------------------------------------------------------------------------------------

def _intervals(d: dict[str, Any], opts: ConvertOptions, name: str) -> tuple[np.ndarray, slice,
                                                                             np.ndarray]:
    """(stamps [ns], rows kept, interval per kept row [s]) of increment data."""
    ns = d["ns"]
    if opts.rate_hz is not None:
        dt = 1.0 / opts.rate_hz
        step = np.diff(ns) / NS_PER_S
        bad = np.nonzero(np.abs(step - dt) > 0.25 * dt)[0]
        if len(bad):
            k = int(bad[0]) + 1
            raise ConvertError(f"{name}: the time column steps {step[bad[0]]:.6g} s at row "
                               f"{k + 1}, not 1/--rate = {dt:.6g} s (a gap, or the wrong rate)"
                               + d.get("hint", ""))
        grid = ns[0] + np.round(np.arange(len(ns)) * (dt * NS_PER_S)).astype(np.int64)
        return grid, slice(0, len(ns)), np.full(len(ns), dt)
    t_s = d.get("t_s")
    step = np.diff(t_s) if t_s is not None else np.diff(ns) / NS_PER_S
    typical = float(np.median(step))
    gap = np.nonzero(step > GAP_FACTOR * typical)[0]
    if len(gap):
        k = int(gap[0])
        raise ConvertError(f"{name}: the time column steps {step[k]:.6g} s at data row {k + 2} "
                           f"against a typical {typical:.6g} s: a gap, and the interval of the "
                           "increment after it is unknown (lost rows, or one long interval?); "
                           "split the file at the gap and convert each part")
    return ns[1:], slice(1, len(ns)), step


def table_to_log(d: dict[str, Any], opts: ConvertOptions, name: str) -> ImuLog:
    """The :class:`ImuLog` of a parsed table (``_READERS`` output), increments as means."""
    from northfinder.graph.io.writer import DEFAULT_T0_NS

    ns, omega, f = d["ns"], d["omega"], d["f"]
    if len(ns) < 2:
        raise ConvertError(f"{name}: {len(ns)} sample(s); need at least 2")
    back = np.nonzero(np.diff(ns) <= 0)[0]
    if len(back):
        raise ConvertError(f"{name}: time does not increase at data row {int(back[0]) + 2}"
                           + d.get("hint", ""))
    bad = unusable_rows(omega, f) if not (d["g_inc"] or d["a_inc"]) else \
        ~(np.all(np.isfinite(omega), axis=1) & np.all(np.isfinite(f), axis=1))
    if bad.any():
        raise ConvertError(f"{name}: empty, non-finite or impossible IMU value at data row "
                           f"{int(np.argmax(bad)) + 1} (|w| <= {PHYSICAL_RATE_LIMIT:g} rad/s, "
                           f"|f| <= {PHYSICAL_ACCEL_LIMIT:g} m/s^2)")
    enc = d["encoder"]
    if d["g_inc"] or d["a_inc"]:
        ns, keep, dt = _intervals(d, opts, name)
        omega, f = omega[keep], f[keep]
        enc = enc[keep] if enc is not None else None
        omega = omega / dt[:, None] if d["g_inc"] else omega
        f = f / dt[:, None] if d["a_inc"] else f
        bad = unusable_rows(omega, f)
        if bad.any():
            raise ConvertError(f"{name}: impossible IMU value at data row "
                               f"{int(np.argmax(bad)) + 1 + keep.start} (an increment over its "
                               f"interval beyond |w| {PHYSICAL_RATE_LIMIT:g} rad/s or |f| "
                               f"{PHYSICAL_ACCEL_LIMIT:g} m/s^2)")
    elif opts.rate_hz is not None:
        raise ConvertError("--rate is for increment data (PSINS, or csv in rad / m/s); rate "
                           "samples carry their own stamps")
    t0_ns = int(ns[0]) if ns[0] >= ABSOLUTE_STAMP_S * NS_PER_S else DEFAULT_T0_NS
    t = (ns - ns[0]).astype(np.float64) / NS_PER_S
    te = th = None
    if enc is not None:
        ok = np.isfinite(enc)
        if ok.sum() < 2:
            raise ConvertError(f"{name}: the encoder column has {int(ok.sum())} value(s)")
        te, th = t[ok], enc[ok]
    site: dict[str, Any] = {}
    if opts.lat_deg is not None:
        site["latitude_deg"] = float(opts.lat_deg)
    if opts.height_m is not None:
        site["height_m"] = float(opts.height_m)
    return ImuLog(t=t, omega_ib_b=np.ascontiguousarray(omega), f_ib_b=np.ascontiguousarray(f),
                  t_encoder=te, theta_encoder=th, interval_mean=bool(d["interval_mean"]),
                  site=site, t0_ns=t0_ns)


def read_foreign_table(path: str | os.PathLike[str], opts: ConvertOptions) -> ImuLog:
    """Read a Kalibr / PSINS / generic CSV file into an :class:`ImuLog` (see module doc)."""
    p = Path(path)
    if not p.is_file():
        raise ConvertError(f"{p}: no such file")
    d = _READERS[opts.fmt](p, opts)
    # a file whose header states its rate and site (PSINS text) fills what the flags left open
    opts = replace(opts, **{k: d[k] for k in ("rate_hz", "lat_deg", "height_m")
                            if k in d and getattr(opts, k) is None})
    return table_to_log(d, opts, p.name)


def _refuse_what_estimators_refuse(log: ImuLog, name: str) -> None:
    """Run the estimators' log checks (:func:`graph.io.validate.check_log`) on the converted
    table: what they would refuse (units, scrambled stamps ...) is refused now, naming the
    input; their findings are :class:`graph.io.LogWarning` warnings."""
    import warnings

    from northfinder.graph.io.errors import LogWarning
    from northfinder.graph.io.validate import check_log

    try:
        _, findings = check_log(log)
    except NorthfinderError as e:
        raise ConvertError(f"{name}: {e}") from None
    for m in findings:
        warnings.warn(f"{name}: {m}", LogWarning, stacklevel=3)


def convert_file(src: str | os.PathLike[str], dst: str | os.PathLike[str],
                 opts: ConvertOptions) -> ImuLog:
    """Convert ``src`` to the MCAP log ``dst`` (written atomically); returns what was written.

    Raises
    ------
    ConvertError
        Bad input, a unit or option missing, or a table the estimators' log checks refuse.
    NorthfinderError
        ``dst`` is ``src`` or cannot be written (missing folder, a directory, FIFO or device
        but a character device; :func:`graph.io.atomic.check_outputs`).
    """
    from northfinder.graph.io.atomic import check_input_file, check_outputs
    from northfinder.graph.io.writer import LogWriter

    s, d = Path(src), Path(dst)
    check_input_file("IN", s)
    check_outputs({"IN": s}, {"-o": d})      # the same output rules as every command
    log = read_foreign_table(s, opts)
    _refuse_what_estimators_refuse(log, s.name)
    with LogWriter(d, site=log.site, t0_ns=log.t0_ns, interval_mean=log.interval_mean) as w:
        w.write_imu(log.t, log.omega_ib_b, log.f_ib_b)
        if log.t_encoder is not None:
            w.write_encoder(log.t_encoder, log.theta_encoder)
    return log
