"""CSV rows of the project's data files, with defects named by file and line.

``#`` lines and blank lines are skipped. A cell longer than Python's csv field
limit (a 60 MB line without a newline, a binary file) is a
:class:`~model.errors.DataFileError`, not a traceback.
"""

import csv
from pathlib import Path

from .errors import DataFileError

__all__ = ["read_data_text", "csv_rows", "csv_cells"]


def read_data_text(path, what):
    """The text of the data file ``path`` (a leading BOM, as spreadsheets write, dropped).

    A missing file is a :class:`~model.errors.DataFileError` "no such ``what``" (e.g. "plan
    file"); an unreadable or non-UTF-8 one says so.
    """
    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, f"no such {what}")
    try:
        return path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise DataFileError(path, f"cannot be read ({e})") from None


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
