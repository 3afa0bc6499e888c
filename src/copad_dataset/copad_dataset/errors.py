"""Errors and repair bookkeeping for reading V2X-Seq-TFD files.

Two outcomes exist for a problem in an input file:

- it cannot be trusted: :class:`DatasetError`, which names the file, the 1-based line (the header is
  line 1) and the column, so the message points straight at the bad cell;
- it is a known, harmless quirk of the dataset: it is repaired, counted in a :class:`RepairReport`
  and logged as a warning on the ``copad_dataset`` logger.
"""
from __future__ import annotations

import logging
from collections import Counter
from contextlib import contextmanager
from os import PathLike

#: The logger every repair is reported on (as a warning).
LOGGER = logging.getLogger('copad_dataset')


class DatasetError(Exception):
    """A file that cannot be read as V2X-Seq-TFD.

    Attributes:
        path: the offending file (str).
        line: 1-based line number (header = line 1), or None when the whole file is concerned.
        column: column name (CSV) or key path (JSON), or None.
        reason: what is wrong, in words.
    """

    def __init__(self, path: str | PathLike, line: int | None = None, column: str | None = None,
                 reason: str = 'invalid data'):
        self.path = str(path)
        self.line = line
        self.column = column
        self.reason = reason
        super().__init__(str(self))

    def __str__(self) -> str:
        where = self.path if self.line is None else f'{self.path}:{self.line}'
        col = '' if self.column is None else f" column '{self.column}':"
        return f'{where}:{col} {self.reason}'

    def __reduce__(self):
        # Keep the error picklable (worker processes) despite the custom __init__.
        return (DatasetError, (self.path, self.line, self.column, self.reason))


class RepairReport:
    """Counts of repairs applied while reading, by kind.

    Kinds used by the reader: 'unsorted' (views whose rows were re-sorted), 'duplicate_row'
    (identical duplicate rows dropped), 'duplicate_conflict' (conflicting duplicates, first kept),
    'off_grid_snapped' (timestamps snapped to the 0.1 s grid), 'velocity_from_positions' (rows
    whose empty velocity was filled by finite differences), 'heading_flip' (headings turned by pi).
    """

    def __init__(self, *, log: bool = True):
        self.counts: Counter[str] = Counter()
        #: One (path, kind, count, detail) entry per call of :meth:`add`.
        self.entries: list[tuple[str, str, int, str]] = []
        #: Log each repair as a warning when added (False: collect only, see :meth:`log_all`).
        self.log = log

    def add(self, kind: str, count: int = 1, *, path: str | PathLike = '', detail: str = '') -> None:
        """Record ``count`` repairs of ``kind`` in ``path`` (no-op for count <= 0); logs a warning."""
        count = int(count)
        if count <= 0:
            return
        self.counts[kind] += count
        self.entries.append((str(path), kind, count, detail))
        if self.log:
            self._warn(str(path), kind, count, detail)

    @staticmethod
    def _warn(path: str, kind: str, count: int, detail: str) -> None:
        LOGGER.warning('%s: repaired %d x %s%s', path, count, kind, f' ({detail})' if detail else '')

    def log_all(self) -> None:
        """Log every entry collected so far (for a report made with ``log=False``)."""
        for entry in self.entries:
            self._warn(*entry)

    def merge(self, other: 'RepairReport') -> None:
        """Add all of ``other``'s repairs to this report (without logging them again)."""
        self.counts.update(other.counts)
        self.entries.extend(other.entries)

    @property
    def total(self) -> int:
        return int(sum(self.counts.values()))

    def __getitem__(self, kind: str) -> int:
        return int(self.counts.get(kind, 0))

    def __bool__(self) -> bool:
        return self.total > 0

    def summary(self) -> str:
        """e.g. ``'3 repairs: duplicate_row=1, unsorted=2'`` or ``'no repairs'``."""
        if not self.total:
            return 'no repairs'
        parts = ', '.join(f'{k}={v}' for k, v in sorted(self.counts.items()))
        return f'{self.total} repair{"s" if self.total != 1 else ""}: {parts}'

    def __repr__(self) -> str:
        return f'RepairReport({self.summary()})'


@contextmanager
def repairs_summarised(verbose: bool = False):
    """While tools read many files: no per-file repair warning (unless ``verbose``); the tool
    prints its :meth:`RepairReport.summary` at the end instead. One warning per file (e.g. the
    heading flips of every roadside file) would drown the progress bar and the errors."""
    old = LOGGER.level
    if not verbose:
        LOGGER.setLevel(logging.ERROR)
    try:
        yield
    finally:
        LOGGER.setLevel(old)
