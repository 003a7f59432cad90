"""JSON-lines results files of the long benchmarks (physics, collision): one record per line.

A run appends its records as it goes (a killed run keeps what it finished; `--resume` reads
them back). Non-finite floats are written as null: JSON has no NaN. Also the `--until HH:MM`
deadline those runs take.
"""

from __future__ import annotations

import datetime
import json
import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any


def clean(value: Any) -> Any:
    """A JSON-safe value: non-finite floats become None, inside dicts too."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    return value


def append_records(path: Path, records: Iterable[dict[str, Any]]) -> None:
    """Append records to `path` (created with its folders), one JSON object per line."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = "".join(
        json.dumps({k: clean(v) for k, v in r.items()}, allow_nan=False) + "\n" for r in records
    )
    with path.open("a", encoding="utf-8") as f:
        f.write(text)
        f.flush()


def append_meta(path: Path, **meta: Any) -> None:
    """Append a run's header record (goals planned as n_goals, and anything else said)."""
    append_records(path, [{"kind": "meta", **meta}])


def read_records(path: Path, take: Callable[[dict[str, Any]], bool]) -> int:
    """Hand every record of `path` to `take` (False: not a kind it knows); the skipped count.

    Lines that are not complete JSON records (a run killed mid-write), of an unknown kind, or
    missing a field `take` needs (KeyError, TypeError, ValueError) are skipped, not raised.
    """
    skipped = 0
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.strip():
            continue
        try:
            skipped += not take(json.loads(line))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            skipped += 1
    return skipped


def deadline(text: str) -> float:
    """HH:MM (local time, today or, if past, tomorrow) as time.time() [s]."""
    now = datetime.datetime.now().astimezone()
    hh, mm = (int(x) for x in text.split(":"))
    at = now.replace(hour=hh, minute=mm, second=0, microsecond=0)
    if at <= now:
        at += datetime.timedelta(days=1)
    return at.timestamp()
