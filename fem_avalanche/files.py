"""Result files written atomically: a temporary name in the same directory, then a rename, so a
crash never leaves a half-written file. CSV cells keep integers exact and floats round-trip."""
from __future__ import annotations

import csv
import io
import json
import os
import tempfile

import numpy as np


def atomic_write(path: str, write) -> None:
    """Call write(tmp_path), then rename tmp_path to path."""
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.basename(path))
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; results are ordinary files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_text(path: str, text: str) -> None:
    def write(tmp):
        with open(tmp, "w") as f:
            f.write(text)
    atomic_write(path, write)


def csv_cell(v) -> str:
    """A CSV cell: strings as they are, integers exactly, floats to round-trip precision."""
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return repr(float(v))


def write_csv(path: str, rows, columns=None) -> None:
    """Rows (dicts) as CSV, atomically; ``columns`` default to the first row's keys."""
    rows = list(rows)
    columns = list(columns or (rows[0] if rows else []))
    text = io.StringIO()
    w = csv.writer(text, lineterminator="\n")  # quotes a cell with a comma (a message)
    w.writerow(columns)
    w.writerows([csv_cell(r[c]) for c in columns] for r in rows)
    atomic_text(path, text.getvalue())


def write_json(path: str, data: dict) -> None:
    atomic_text(path, json.dumps(data, indent=2) + "\n")
