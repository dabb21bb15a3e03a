"""CSV rows of the project's data files, with defects named by file and line.

``#`` lines and blank lines are skipped. A cell longer than Python's csv field
limit (a 60 MB line without a newline, a binary file) is a
:class:`~model.errors.DataFileError`, not a traceback.
"""

import csv

from .errors import DataFileError

__all__ = ["csv_rows", "csv_cells"]


def csv_cells(text, source, line):
    """The stripped cells of one CSV line ``text`` (file ``source``, 1-based ``line``)."""
    try:
        return [c.strip() for c in next(csv.reader([text]), [])]
    except csv.Error as e:
        raise DataFileError(source, f"not a CSV line of this kind ({e}; {len(text):,} characters)", line) from None


def csv_rows(text, source):
    """``[(line, cells), ...]`` of ``text``: non-empty rows whose first cell does not start with ``#``."""
    rows = []
    reader = csv.reader(text.splitlines())
    try:
        for i, r in enumerate(reader, 1):
            if r and not r[0].lstrip().startswith("#"):
                rows.append((i, [c.strip() for c in r]))
    except csv.Error as e:
        raise DataFileError(source, f"not a CSV file of this kind ({e})", reader.line_num) from None
    return rows
