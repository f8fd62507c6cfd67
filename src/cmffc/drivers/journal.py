"""A session's log written as the session goes, so that a crash loses at most a second.

A robot session or an emulator keeps its log in preallocated arrays and writes the
finished CSV file once it ends (staged, then moved: `cmffc.outputs.staging`). A process
killed outright (``kill -9``, a power cut of the PC, a crash) never reaches that end. The
journal writes the same rows to the same file *while* the session runs: one row after
each cycle's answer has gone out (in the cycle's slack, a few µs), handed to the kernel
every ``flush_every`` rows (one second of cycles). After a kill the file holds every
cycle but at most the last second's; after an orderly end the finished file replaces it
whole.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["Journal", "LoopJournal", "format_value"]


def format_value(value: object) -> str:
    """A CSV cell: text as it is, a number as ``repr(float)`` (exact, read back bit-equal)."""
    return value if isinstance(value, str) else repr(float(value))  # type: ignore[arg-type]


class Journal:
    """Rows of a log appended to a CSV file as they are recorded; see the module doc.

    Args:
        path: the CSV file (its folder is made; an existing file is replaced).
        header: the column names.
        cycle: the loop's cycle [s]; the file is flushed once per second of rows.
        count: how many rows are recorded now, read at each `write` (with ``row``; a
            journal fed by `append` needs neither).
        row: the cells of row ``k``, called once per row, in order.
    """

    def __init__(
        self,
        path: Path,
        header: Sequence[str],
        cycle: float,
        count: Callable[[], int] | None = None,
        row: Callable[[int], Sequence[object]] | None = None,
    ) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.count, self.row = path, count, row
        self.flush_every = max(1, math.ceil(1.0 / cycle)) if cycle > 0 else 1
        #: the rows written so far
        self.written = 0
        self._unflushed = 0
        # rows wait in memory and go to the file whole, in one write(2) each second: a
        # process killed at any point leaves whole lines (a buffered file object would
        # flush whenever its buffer filled, in the middle of a row)
        self._buffer = io.StringIO()
        self._writer = csv.writer(self._buffer)  # the lines of write_csv: "\r\n"
        self._fd: int | None = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._writer.writerow(header)
        self.flush()

    def append(self, cells: Sequence[object]) -> None:
        """Write one row; flush once a second's rows wait."""
        if self._fd is None:
            return
        self._writer.writerow([format_value(v) for v in cells])
        self.written += 1
        self._unflushed += 1
        if self._unflushed >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        """Hand the waiting rows to the kernel, whole, in one write."""
        if self._fd is None:
            return
        data = self._buffer.getvalue().encode()
        view = memoryview(data)
        while view:  # a regular file takes it in one call; a short write is resumed
            view = view[os.write(self._fd, view) :]
        self._buffer.seek(0)
        self._buffer.truncate()
        self._unflushed = 0

    def write(self) -> None:
        """Append the rows ``count`` says were recorded since the last call."""
        if self.count is None or self.row is None:
            return
        end = self.count()
        while self.written < end and self._fd is not None:
            self.append(self.row(self.written))

    def close(self) -> None:
        """Write what is left and close the file (the finished log may then replace it)."""
        if self._fd is None:
            return
        self.write()
        self.flush()
        os.close(self._fd)
        self._fd = None


class LoopJournal:
    """An emulator's log journalled as its closed loop runs (`run_loop`'s ``on_sample``).

    Args:
        path: the CSV file.
        header: the column names.
        row: the cells of sample ``k`` of the live log (a `SimulationResult`), or None
            for a sample the log leaves out (the UR emulator's wait for the program).
        cycle: the loop's cycle [s].
    """

    def __init__(
        self,
        path: Path,
        header: Sequence[str],
        row: Callable[[Any, int], Sequence[object] | None],
        cycle: float,
    ) -> None:
        self.row = row
        self.journal = Journal(path, header, cycle)

    def __call__(self, log: Any, k: int) -> None:
        """Journal sample ``k`` of the live ``log``."""
        cells = self.row(log, k)
        if cells is not None:
            self.journal.append(cells)

    def close(self) -> None:
        """Close the file (the emulator's finished log may then replace it)."""
        self.journal.close()
