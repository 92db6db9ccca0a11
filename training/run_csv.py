"""A run's losses.csv: written atomically, read back checked, and its columns looked up by name.

The header names the columns (``step`` first); every reader finds a column by its name
(:class:`LossColumns`), never by its place, so a family may add a column without moving the others.
"""

from __future__ import annotations

import csv
import math

import numpy as np

from throwing import fileio
from throwing.errors import UserError

#: Largest step a training state or a row of losses.csv may claim (far beyond any run; a tampered
#: 10^15 is refused).
MAX_STEP = 10**9
#: Largest losses.csv read (a paper-scale run writes about 20 MB).
MAX_CSV_BYTES = 256 * 1024 * 1024


def write_csv(path, rows, fields):
    """losses.csv: the header `fields` and the rows, atomically (:func:`throwing.fileio.write_bytes`)."""
    import io

    text = io.StringIO(newline="")
    wr = csv.writer(text)
    wr.writerow(fields)
    wr.writerows(rows)
    fileio.write_bytes(path, text.getvalue().encode())


def _csv_lines(path) -> list[list[str]]:
    """The non-empty CSV lines of a losses file (a regular file of at most :data:`MAX_CSV_BYTES`)."""
    data = fileio.read_regular(path, "losses file", MAX_CSV_BYTES)
    try:
        lines = list(csv.reader(data.decode("utf-8").splitlines()))
    except (UnicodeDecodeError, csv.Error) as e:
        raise UserError(f"losses file {path} is not a CSV file ({type(e).__name__})") from None
    return [r for r in lines if r]


def read_losses_csv(path) -> tuple[tuple[str, ...], list[tuple]]:
    """(fields, rows) of a run's losses.csv, read through :func:`throwing.fileio.read_regular` (a
    regular file of at most :data:`MAX_CSV_BYTES`) and checked: a header of names starting with
    ``step``, and every row as many finite numbers, its step a whole number >= 0. UserError (one
    line, naming the row) otherwise."""
    lines = _csv_lines(path)
    if not lines:
        raise UserError(f"losses file {path} is empty (no header)")
    fields = tuple(f.strip() for f in lines[0])
    if fields[0] != "step" or not all(fields):
        raise UserError(f"losses file {path}: the header must name its columns, 'step' first")
    rows = []
    for i, r in enumerate(lines[1:], 2):
        if len(r) != len(fields):
            raise UserError(f"losses file {path}: line {i} has {len(r)} values, the header {len(fields)}")
        try:
            values = [float(v) for v in r]
        except ValueError:
            raise UserError(f"losses file {path}: line {i} holds a value that is not a number") from None
        if not all(map(math.isfinite, values)):
            raise UserError(f"losses file {path}: line {i} holds a value that is not finite")
        if values[0] < 0 or values[0] != int(values[0]) or values[0] > MAX_STEP:
            raise UserError(f"losses file {path}: line {i}: step {r[0]} is not a whole number in [0, {MAX_STEP}]")
        rows.append((int(values[0]), *values[1:]))
    return fields, rows


class LossColumns:
    """The rows of a losses.csv as columns named by its header: ``columns["loss_d"]`` is that
    column, an array (n,) of float64; ``len(columns)`` the number of rows."""

    def __init__(self, fields, rows):
        self.fields = tuple(fields)
        self.array = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(self.fields))

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self.fields:
            raise KeyError(f"losses.csv has no column '{name}' (columns: {', '.join(self.fields)})")
        return self.array[:, self.fields.index(name)]

    def __contains__(self, name: str) -> bool:
        return name in self.fields

    def __len__(self) -> int:
        return len(self.array)


def csv_row(fields, named: dict) -> tuple:
    """One row of losses.csv: the values of `named` (column name -> number) in the order of the
    header `fields`; ValueError (a family's mistake, not the user's) when the names differ."""
    if set(named) != set(fields):
        raise ValueError(f"the row's columns {sorted(named)} are not the header's {sorted(fields)}")
    return tuple(named[f] for f in fields)
