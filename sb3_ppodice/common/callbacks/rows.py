"""Shared pieces of the callbacks: the CSV rows a harness reads without TensorBoard."""

import csv
import os
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["AUTO", "CsvPath", "CsvRows"]

CsvPath = str | os.PathLike[str] | None
# csv_path value meaning "a file in the logger's folder"
AUTO = "auto"


class CsvRows:
    """
    Appends rows to a CSV file, writing the header when the file is new or empty.

    :param path: The file; ``"auto"``: ``default_name`` in the logger's folder, resolved by :meth:`open`;
        None: no file
    :param fieldnames: The columns
    :param default_name: File name used with ``path="auto"``
    """

    def __init__(self, path: CsvPath, fieldnames: Sequence[str], default_name: str) -> None:
        self.requested = None if path is None else os.fspath(path)
        self.auto = self.requested == AUTO
        self.path = None if self.auto else self.requested
        self.default_name = default_name
        self.fieldnames = list(fieldnames)
        self._pending: list[dict[str, Any]] = []

    def open(self, log_dir: str | None) -> None:
        """
        Resolve ``"auto"`` to ``log_dir`` (each ``learn()`` call: a fresh run may log to a new folder),
        create the folder and check that an existing file has the same columns.

        :param log_dir: The logger's folder (``logger.get_dir()``)
        """
        if self.auto:
            if log_dir is None:
                raise ValueError('csv_path="auto" writes to the logger\'s folder, but the logger has none: pass a path')
            self.flush()  # rows queued for a previous folder stay there
            self.path = os.path.join(log_dir, self.default_name)
        if self.path is None:
            return
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        if os.path.exists(self.path) and os.path.getsize(self.path) > 0:
            with open(self.path, newline="") as file:
                header = next(csv.reader(file), [])
            if header != self.fieldnames:
                raise ValueError(f"{self.path} exists with columns {header}, expected {self.fieldnames}: use another csv_path")

    def add(self, row: Mapping[str, Any]) -> None:
        """Queue a row (``None`` values become empty cells); :meth:`flush` writes it."""
        if self.path is not None:
            self._pending.append({key: ("" if value is None else value) for key, value in row.items()})

    def flush(self) -> None:
        """Write the queued rows."""
        if self.path is None or not self._pending:
            return
        new_file = not os.path.exists(self.path) or os.path.getsize(self.path) == 0
        with open(self.path, "a", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=self.fieldnames)
            if new_file:
                writer.writeheader()
            writer.writerows(self._pending)
        self._pending = []
