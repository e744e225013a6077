"""JSON-lines logs (metrics.jsonl, evals.jsonl, summaries), read while a writer may still be
appending: the one reader every part of gyre uses."""
from __future__ import annotations

import json
import pathlib


def read_records(path: str | pathlib.Path) -> list[dict]:
    """Every complete record of a JSON-lines file ([] when it does not exist). A torn last
    line (a writer mid-line, or killed there) is left out; a bad line before the last is
    corruption and raises ValueError naming the file and line."""
    path = pathlib.Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        return []
    lines = text.split('\n')
    records = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            if n >= len(lines) - 1:  # the last line, with or without its newline
                break
            raise ValueError(f'{path}:{n}: not a JSON line') from None
        if not isinstance(rec, dict):
            raise ValueError(f'{path}:{n}: a JSON line that is not an object')
        records.append(rec)
    return records


def write_records(path: str | pathlib.Path, records: list[dict]) -> None:
    """Replace a JSON-lines file by these records (one json.dumps line each)."""
    pathlib.Path(path).write_text(''.join(json.dumps(r) + '\n' for r in records))
