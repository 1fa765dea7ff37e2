"""The delimited text table every sensor export is: metadata lines, a header row, value rows.

Values are read column by column, so that a cell that is no number fails in one line naming the
file, the line and the column (``MotionFileError``). An empty cell is no error: exports leave a
quantity empty in a packet that lacked it (the readers decide what that means).
"""

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imu_pose.errors import MotionFileError
from imu_pose.textfile import read_text


@dataclass(frozen=True)
class Table:
    path: Path
    metadata: list[tuple[int, str]]  # (line number, text) of the lines before the header row
    header_line: int
    columns: dict[str, int]  # column name -> index
    lines: np.ndarray  # (R,) the line number of each row
    cells: list[list[str]]  # rows of stripped cells, padded to the header's width

    def has(self, name: str) -> bool:
        return name in self.columns

    def require(self, names: list[str]) -> None:
        missing = [n for n in names if n not in self.columns]
        if missing:
            raise MotionFileError(self.path, f"no column {', '.join(missing)} in the header row", self.header_line)

    def filled(self, name: str) -> np.ndarray:
        """(R,) whether each row has a value in column ``name`` (False for every row without it)."""
        if name not in self.columns:
            return np.zeros(len(self.cells), dtype=bool)
        i = self.columns[name]
        return np.array([row[i] != "" for row in self.cells], dtype=bool)

    def numbers(self, name: str, rows: np.ndarray, kind: Callable[[str], float | int] = float) -> np.ndarray:
        """Column ``name`` of ``rows`` (indexes), every cell a number (an empty one too is an error)."""
        i = self.columns[name]
        values = []
        for r in rows:
            cell = self.cells[r][i]
            try:
                values.append(kind(cell))
            except ValueError:
                what = "an empty cell" if cell == "" else f"{cell!r}"
                raise MotionFileError(self.path, f"column {name}: {what} is no number", int(self.lines[r])) from None
        array = np.asarray(values, dtype=np.int64 if kind is int else np.float64)
        if kind is float and not np.all(np.isfinite(array)):
            bad = int(rows[np.flatnonzero(~np.isfinite(array))[0]])
            message = f"column {name}: {self.cells[bad][i]!r} is not finite"
            raise MotionFileError(self.path, message, int(self.lines[bad]))
        return array

    def vectors(self, names: list[str], rows: np.ndarray) -> np.ndarray:
        """(len(rows), len(names)) numbers from several columns."""
        return np.column_stack([self.numbers(n, rows) for n in names])


def read_table(path: Path, is_header: Callable[[list[str]], bool], comment: str | None = None) -> Table:
    """The first row for which ``is_header`` holds (its cells stripped) is the header; the lines
    before it (and, with ``comment``, lines starting with it anywhere) are metadata; blank lines
    are skipped. Cells are split on tabs if the header row has one, else on commas or semicolons."""
    metadata: list[tuple[int, str]] = []
    header: list[str] | None = None
    header_line, delimiter = 0, ","
    lines, cells = [], []
    for number, raw in enumerate(read_text(path).lstrip("\ufeff").splitlines(), start=1):  # a BOM is no text
        text = raw.strip()
        if not text or (comment is not None and text.startswith(comment)):
            if text:
                metadata.append((number, text))
            continue
        if header is None:
            delimiter = "\t" if "\t" in raw else (";" if ";" in raw and "," not in raw else ",")
            names = [c.strip() for c in raw.split(delimiter)]
            if is_header(names):
                header, header_line = _trimmed(names), number
            else:
                metadata.append((number, text))
            continue
        row = [c.strip() for c in raw.split(delimiter)]
        if len(row) > len(header) and any(row[len(header) :]):
            raise MotionFileError(path, f"{len(row)} values in a row of {len(header)} columns", number)
        lines.append(number)
        cells.append(row[: len(header)] + [""] * (len(header) - len(row)))
    if header is None:
        raise MotionFileError(path, "no header row (the column names) found")
    if not cells:
        raise MotionFileError(path, "no samples after the header row", header_line)
    columns = {name: i for i, name in enumerate(header) if name}
    return Table(Path(path), metadata, header_line, columns, np.asarray(lines), cells)


def _trimmed(names: list[str]) -> list[str]:
    """The header's names without the empty ones a trailing delimiter leaves."""
    while names and not names[-1]:
        names.pop()
    return names
