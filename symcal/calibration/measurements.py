"""Measurement data of a calibration: the CSV format, its reader and writer.

One pose per row; a header row names the columns; lines whose first non-blank
character is ``#`` are comments.

* ``q1 … qf`` — the actuated readings, in the spec's actuated order (limb order,
  copies expanded): ``reading = q − q(home) + home_reading``
  (:meth:`~symcal.numeric.instance.Instance.readings`);
* ``x y z`` — the measured point in the measurement (tracker) frame;
* ``qw qx qy qz`` (optional) — the measured orientation of the probe in the
  tracker frame, a unit quaternion with the scalar first (one rounded to a few
  decimals, norm within :data:`QUATERNION_NORMALIZE_TOL` of 1, is normalised with
  a note).  Without them the data is position-only.  Column names are
  case-insensitive (``Q1``, ``X``, ``QW``).

Lengths are metres unless ``length_unit="mm"``; angles (revolute readings) are
radians.  Extra columns are ignored (:attr:`Measurements.notes` says which).
Every problem raises :class:`~symcal.errors.DataError` with one line naming the
file, the row (1-based line number in the file) and the column.

>>> import io
>>> text = "q1,q2,q3,x,y,z\\n# a comment\\n0.1,0.2,0.3,1.0,2.0,3.0\\n"
>>> m = read_measurements(io.StringIO(text), n_actuated=3, source="demo.csv")
>>> m.n_poses, m.position_only, m.positions[0].tolist()
(1, True, [1.0, 2.0, 3.0])
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass, field

import numpy as np

from symcal.errors import DataError

#: A number in the data file: decimal digits with an optional sign, decimal point and exponent.
#: Python's ``float`` also reads ``1_000`` (digit grouping), which no CSV writer produces and
#: which is more often two numbers run together than one: refused, as a spreadsheet would.
PLAIN_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
#: Largest deviation of a quaternion's norm from 1 read as a unit quaternion as it is.
QUATERNION_TOL = 1e-6
#: Largest accepted deviation of a quaternion's norm from 1: beyond :data:`QUATERNION_TOL`
#: and up to this the quaternion is normalised, with a note (4 decimals leave up to
#: about 1e-4); beyond it the row is refused.
QUATERNION_NORMALIZE_TOL = 1e-3
#: Length units accepted by :func:`read_measurements` and their factor to metres.
LENGTH_UNITS = {"m": 1.0, "mm": 1e-3}
#: The orientation columns, scalar first.
QUATERNION_COLUMNS = ("qw", "qx", "qy", "qz")
#: The position columns.
POSITION_COLUMNS = ("x", "y", "z")
#: Largest data file accepted (rows), so that a wrong file is refused up front.
MAX_ROWS = 100_000
#: The comment line of ``symcal simulate`` that names the mechanism and the seed of the data
#: (:func:`simulated_comment` writes it, :func:`simulated_seed` reads it back).
SIMULATED_BY = re.compile(r"simulated by symcal for (?P<name>.+) \(seed (?P<seed>\d+), [a-z]+ pose selection\)")


@dataclass(frozen=True)
class Measurements:
    """Poses measured by a tracker, in SI units.

    Attributes
    ----------
    readings : ndarray, shape (N, f)
        Actuated readings (metres or radians), spec actuated order.
    positions : ndarray, shape (N, 3)
        Measured points in the tracker frame (metres).
    quaternions : ndarray, shape (N, 4), or None
        Unit quaternions ``(qw, qx, qy, qz)``; None for position-only data.
    source : str
        File name (for messages).
    rows : tuple of int
        Line number in the file of every pose (for messages).
    notes : tuple of str
        E.g. which extra columns were ignored.
    seed : tuple or None
        ``(mechanism name, seed)`` that ``symcal simulate`` recorded in the file's comment
        header (:func:`simulated_seed`); None for data that say nothing of a seed (measured data).
    """

    readings: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray | None
    source: str = "<data>"
    rows: tuple = ()
    notes: tuple = field(default=())
    seed: tuple | None = None

    @property
    def n_poses(self) -> int:
        return int(self.readings.shape[0])

    @property
    def position_only(self) -> bool:
        return self.quaternions is None

    def rotations(self) -> np.ndarray:
        """Measured orientations as rotation matrices, shape (N, 3, 3)."""
        from scipy.spatial.transform import Rotation

        if self.quaternions is None:
            raise DataError(f"{self.source}: position-only data has no orientations")
        q = self.quaternions
        return Rotation.from_quat(np.c_[q[:, 1:], q[:, :1]]).as_matrix()

    def subset(self, index) -> "Measurements":
        """The poses ``index`` (a sequence of 0-based pose numbers)."""
        idx = np.asarray(index, dtype=int)
        return Measurements(
            self.readings[idx], self.positions[idx], None if self.quaternions is None else self.quaternions[idx],
            self.source, tuple(self.rows[k] for k in idx) if self.rows else (), self.notes, self.seed,
        )

    def without_orientation(self) -> "Measurements":
        return Measurements(self.readings, self.positions, None, self.source, self.rows, self.notes, self.seed)


def _fail(source: str, row, column, problem: str) -> DataError:
    where = source
    if row is not None:
        where += f", row {row}"
    if column is not None:
        where += f", column {column}"
    return DataError(f"{where}: {problem}")


def read_measurements(path, n_actuated: int, length_unit: str = "m", position_only: bool = False,
                      source: str | None = None, prismatic=None) -> Measurements:
    """Read and validate a measurement CSV (format in the module docstring).

    Parameters
    ----------
    path : str, os.PathLike or text stream
    n_actuated : int
        ``f``, the number of actuated readings per pose (columns ``q1 … qf``).
    length_unit : {"m", "mm"}
        Unit of the lengths in the file: positions and prismatic readings.
        Revolute readings are radians either way.
    position_only : bool
        Ignore the orientation columns even if present.
    source : str, optional
        Name used in messages (default: the path).
    prismatic : sequence of bool, shape (f,), optional
        Which readings are lengths (converted with ``length_unit``); default none.

    Returns
    -------
    Measurements
        In metres and radians.

    Raises
    ------
    DataError
        Missing columns, a non-numeric or non-finite value, a non-unit
        quaternion, a duplicated pose, or no data rows.
    """
    if length_unit not in LENGTH_UNITS:
        raise DataError(f"unknown length unit {length_unit!r}; use one of {', '.join(LENGTH_UNITS)}")
    if hasattr(path, "read"):
        name = source or getattr(path, "name", "<data>")
        return _parse(path, n_actuated, length_unit, position_only, str(name), prismatic)
    name = source or os.fspath(path)
    if not os.path.exists(path):
        raise DataError(f"{name}: data file does not exist")
    if not os.path.isfile(path):
        raise DataError(f"{name}: not a regular file")
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:  # -sig: a spreadsheet's byte-order mark
            return _parse(fh, n_actuated, length_unit, position_only, name, prismatic)
    except UnicodeDecodeError:
        raise DataError(f"{name}: not a UTF-8 text file") from None
    except OSError as exc:
        raise DataError(f"{name}: cannot read: {exc.strerror}") from None


def simulated_comment(name: str, seed: int, selection: str) -> str:
    """The comment line of ``symcal simulate``: the mechanism, the seed and the pose selection."""
    return f"simulated by symcal for {name} (seed {seed}, {selection} pose selection)"


def simulated_seed(comment: str):
    """``(mechanism name, seed)`` of a :func:`simulated_comment` line (without the ``#``), or None."""
    m = SIMULATED_BY.fullmatch(comment.strip())
    return (m["name"], int(m["seed"])) if m else None


def _fields(text: str, source: str, line_no: int) -> list:
    """The fields of one CSV line; a malformed one (a field longer than the csv module's limit, a
    stray quote) is a :class:`DataError` naming the row."""
    try:
        return next(csv.reader([text]))
    except csv.Error as exc:
        if "field larger than field limit" in str(exc):
            raise _fail(source, line_no, None, f"a field longer than {csv.field_size_limit():,} characters: not a "
                                               "number (is this the data file?)") from None
        raise _fail(source, line_no, None, f"not a CSV row: {exc}") from None


def _parse(fh, n_actuated: int, length_unit: str, position_only: bool, source: str, prismatic=None) -> Measurements:
    lines, seed = _data_lines(fh, source)
    header, cols, use_quat, notes = _header(lines, n_actuated, position_only, source)
    data, rows = _values(lines, header, cols, source)
    A = np.array(data, dtype=float)
    f = n_actuated
    readings, positions = A[:, :f], A[:, f: f + 3] * LENGTH_UNITS[length_unit]
    if prismatic is not None:
        readings = scale_readings(readings, prismatic, length_unit)
    quats = _unit_quaternions(A[:, f + 3: f + 7], rows, notes, source) if use_quat else None
    seen = {}
    for k, r in enumerate(readings):
        key = tuple(r.tolist())
        if key in seen:
            raise _fail(source, rows[k], "q1..q%d" % f, f"duplicated pose: the same readings as row {seen[key]}")
        seen[key] = rows[k]
    return Measurements(readings, positions, quats, source, tuple(rows), tuple(notes), seed)


def _data_lines(fh, source: str) -> tuple:
    """``(lines, seed)``: the (line number, text) of the non-comment, non-blank lines and the ``(name, seed)`` of
    the first comment of symcal simulate."""
    lines = []  # (line number, text) of non-comment, non-blank lines
    seed = None  # (name, seed) of the first comment of symcal simulate
    for k, line in enumerate(fh, 1):
        if k == 1:
            line = line.lstrip("\ufeff")  # a byte-order mark read from a stream
        s = line.strip()
        if s.startswith("#") and seed is None:
            seed = simulated_seed(s[1:])
        if not s or s.startswith("#"):
            continue
        lines.append((k, line))
        if len(lines) > MAX_ROWS + 1:
            raise _fail(source, k, None, f"more than {MAX_ROWS} data rows; split the file")
    if not lines:
        raise _fail(source, None, None, "no header row (expected columns q1..qf, x, y, z [, qw, qx, qy, qz])")
    return lines, seed


def _header(lines, n_actuated: int, position_only: bool, source: str) -> tuple:
    """The checked header row: ``(header, columns read, orientation read, notes)``."""
    header_line, header_text = lines[0]
    qcols = [f"q{i}" for i in range(1, n_actuated + 1)]
    need = qcols + list(POSITION_COLUMNS)
    known = set(need) | set(QUATERNION_COLUMNS)
    # the column names are case-insensitive (Q1, X, QW); other columns keep their spelling
    header = [h.strip().lower() if h.strip().lower() in known else h.strip()
              for h in _fields(header_text, source, header_line)]
    if len(set(header)) != len(header):
        dup = next(h for h in header if header.count(h) > 1)
        raise _fail(source, header_line, dup, "column appears twice in the header")
    missing = [c for c in need if c not in header]
    if missing:
        separator = next((c for c in (";", "\t", "|") if len(header) == 1 and c in header[0]), None)
        raise _fail(source, header_line, missing[0],
                    f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                    f"(expected q1..q{n_actuated}, x, y, z [, qw, qx, qy, qz])"
                    + (f"; the header has no commas but {separator!r}: the columns must be separated by commas"
                       if separator else ""))
    have_quat = [c in header for c in QUATERNION_COLUMNS]
    if any(have_quat) and not all(have_quat):
        gone = [c for c, h in zip(QUATERNION_COLUMNS, have_quat) if not h]
        raise _fail(source, header_line, gone[0], "orientation needs all four columns qw, qx, qy, qz")
    use_quat = all(have_quat) and not position_only
    used = need + (list(QUATERNION_COLUMNS) if all(have_quat) else [])
    extra = [h for h in header if h not in used]
    notes = []
    if extra:
        notes.append(f"ignored column{'s' if len(extra) > 1 else ''}: {', '.join(extra)}")
    if all(have_quat) and position_only:
        notes.append("orientation columns ignored (position only)")
    cols = need + (list(QUATERNION_COLUMNS) if use_quat else [])
    return header, cols, use_quat, notes


def _values(lines, header, cols, source: str) -> tuple:
    """``(values, line numbers)`` of the data rows: per row the plain finite numbers of ``cols``."""
    index = {h: k for k, h in enumerate(header)}
    data, rows = [], []
    for line_no, text in lines[1:]:
        fields = _fields(text, source, line_no)
        if len(fields) != len(header):
            raise _fail(source, line_no, None, f"{len(fields)} fields, the header has {len(header)}")
        vals = []
        for c in cols:
            raw = fields[index[c]].strip()
            try:
                v = float(raw)
            except ValueError:
                raise _fail(source, line_no, c, f"not a number: {raw[:30]!r}") from None
            if not math.isfinite(v):
                raise _fail(source, line_no, c, f"not a finite number: {raw[:30]!r}")
            if not PLAIN_NUMBER.fullmatch(raw):
                raise _fail(source, line_no, c, f"not a plain decimal number: {raw[:30]!r} (digits with an optional "
                                                f"sign, decimal point and exponent)")
            vals.append(v)
        data.append(vals)
        rows.append(line_no)
    if not data:
        raise _fail(source, None, None, "no data rows after the header")
    return data, rows


def _unit_quaternions(quats, rows, notes, source: str) -> np.ndarray:
    """The quaternion columns checked unit (:data:`QUATERNION_NORMALIZE_TOL`), those off by more than
    :data:`QUATERNION_TOL` normalised (with a note)."""
    norms = np.linalg.norm(quats, axis=1)
    deviation = np.abs(norms - 1.0)
    bad = np.flatnonzero(deviation > QUATERNION_NORMALIZE_TOL)
    if bad.size:
        k = int(bad[0])
        raise _fail(source, rows[k], "qw..qz", f"quaternion is not unit (norm {norms[k]:.9g}, tolerance "
                                               f"{QUATERNION_NORMALIZE_TOL:g}); give unit quaternions")
    rounded = np.flatnonzero(deviation > QUATERNION_TOL)
    if rounded.size:  # rounded to a few decimals: normalised (the rows within QUATERNION_TOL stay as read)
        quats[rounded] /= norms[rounded, None]
        k = int(rounded[np.argmax(deviation[rounded])])
        notes.append(f"{rounded.size} quaternion{'s' if rounded.size > 1 else ''} normalised (largest norm "
                     f"deviation {deviation[k]:.2g} at row {rows[k]}, within {QUATERNION_NORMALIZE_TOL:g})")
    return quats


#: :func:`check_readings`: prismatic readings a median of more than this many times the machine's
#: size from their home reading are not lengths in metres (millimetres read as metres).
MM_READING_FACTOR = 10.0
#: :func:`check_readings`: the smallest difference (m) between a leg's length at home and its
#: home reading for which absolute leg lengths are told apart from displacements.
ABSOLUTE_READING_MIN = 0.05


def check_readings(m: Measurements, home_readings, home_values, prismatic, size: float) -> None:
    """Refuse prismatic readings that follow another convention than the instance's.

    A reading is ``q − q(home) + home_reading`` (:meth:`~symcal.numeric.instance.Instance.readings`).
    Refused, naming the file and the column:

    * readings in millimetres read as metres: the readings of the column lie a median of more
      than :data:`MM_READING_FACTOR` × ``size`` from its home reading;
    * absolute leg lengths where displacements from home are expected: the leg's MDH
      value at home ``L`` differs from the home reading ``h`` by at least
      :data:`ABSOLUTE_READING_MIN`, and in every prismatic column every reading is closer
      to ``L`` than to ``h``.

    Parameters
    ----------
    m : Measurements
    home_readings, home_values : array_like, shape (f,)
        The readings and the measured MDH joint values at home.
    prismatic : sequence of bool, shape (f,)
    size : float
        The machine's size (m), e.g. the largest distance of a joint from the base origin.

    Raises
    ------
    DataError
    """
    h = np.asarray(home_readings, dtype=float)
    L = np.asarray(home_values, dtype=float)
    cols = [j for j, p in enumerate(prismatic) if p]
    for j in cols:
        far = float(np.median(np.abs(m.readings[:, j] - h[j])))  # one far blunder is a pose that does not close
        if far > MM_READING_FACTOR * size:
            raise _fail(m.source, None, f"q{j + 1}",
                        f"the readings lie a median {far:.3g} m from home on a machine of {size:.3g} m: the lengths "
                        f"look like millimetres: pass --length-unit mm (length_unit='mm')")
    absolute = [j for j in cols if abs(L[j] - h[j]) >= ABSOLUTE_READING_MIN
                and np.all(np.abs(m.readings[:, j] - L[j]) < np.abs(m.readings[:, j] - h[j]))]
    if cols and absolute == cols:
        j = cols[0]
        raise _fail(m.source, None, f"q{j + 1}",
                    f"the readings look like absolute leg lengths (median {np.median(m.readings[:, j]):.4g} m; "
                    f"the leg is {L[j]:.4g} m long at home), but the spec expects the displacement from home "
                    f"(reading = q - q(home) + home_reading, {h[j]:.4g} at home): subtract the home lengths from the "
                    f"readings, or give them as the spec's home_reading (one per copy of each [[limbs]] table; here "
                    f"{', '.join(f'{L[k]:.6g}' for k in cols)})")


def scale_readings(readings, prismatic, length_unit: str) -> np.ndarray:
    """Readings in SI: the prismatic columns (boolean mask, shape (f,)) times the unit factor."""
    r = np.array(readings, dtype=float)
    mask = np.asarray(prismatic, dtype=bool)
    r[:, mask] *= LENGTH_UNITS[length_unit]
    return r


def format_measurements(m: Measurements, comments=()) -> str:
    """The CSV text of ``m`` (metres, radians; ``repr`` precision; header, comments first).

    The output reads back to the same numbers with :func:`read_measurements`.
    """
    out = io.StringIO()
    for c in comments:
        for line in str(c).splitlines() or [""]:
            out.write(f"# {line}\n")
    f = m.readings.shape[1]
    header = [f"q{i}" for i in range(1, f + 1)] + list(POSITION_COLUMNS)
    if m.quaternions is not None:
        header += list(QUATERNION_COLUMNS)
    out.write(",".join(header) + "\n")
    for k in range(m.n_poses):
        vals = list(m.readings[k]) + list(m.positions[k])
        if m.quaternions is not None:
            vals += list(m.quaternions[k])
        out.write(",".join(repr(float(v)) for v in vals) + "\n")
    return out.getvalue()


def quaternions_from_rotations(R) -> np.ndarray:
    """Unit quaternions ``(qw, qx, qy, qz)`` with ``qw ≥ 0`` of rotations, shape (N, 4)."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()  # (x, y, z, w)
    q = np.c_[q[:, 3:], q[:, :3]]
    q[q[:, 0] < 0] *= -1
    return q


__all__ = [
    "ABSOLUTE_READING_MIN", "LENGTH_UNITS", "MAX_ROWS", "MM_READING_FACTOR", "Measurements", "QUATERNION_NORMALIZE_TOL",
    "QUATERNION_TOL", "check_readings", "format_measurements", "quaternions_from_rotations", "read_measurements",
    "scale_readings", "simulated_comment", "simulated_seed",
]
