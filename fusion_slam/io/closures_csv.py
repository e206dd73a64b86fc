"""``loop_closures.csv``: its columns, its rows, its writer and its reader, in one place.

One row per loop-closure proposal with its verdict; the columns are the fields of
:class:`fusion_slam.types.ClosureDecision` in their order (:data:`CLOSURE_COLUMNS`). ``accepted``
and ``heading_only`` are written as 0/1; floats as Python's ``repr`` (``nan`` where a proposal was
not registered). The reader needs the first six columns (:data:`REQUIRED_COLUMNS`), accepts
``accepted`` as 0/1 or true/false, blank optional cells (NaN, ``reason`` ""), and a file without
``heading_only`` (False). :data:`CLOSURE_DTYPE` is the numeric table the evaluation works on.
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from fusion_slam import FusionSlamError
from fusion_slam.atomic import atomic_path
from fusion_slam.types import ClosureDecision

CLOSURE_COLUMNS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(ClosureDecision))
REQUIRED_COLUMNS: tuple[str, ...] = CLOSURE_COLUMNS[:6]  # query .. accepted

# The columns the evaluation reads, as one structured array (eval.closures.closure_table).
CLOSURE_DTYPE = np.dtype(
    [
        ("query", np.int64),
        ("match", np.int64),
        ("query_t_us", np.int64),
        ("match_t_us", np.int64),
        ("score", np.float64),
        ("accepted", np.bool_),
        ("heading_only", np.bool_),  # a yaw-only factor, not a closure (absent: False)
        ("dyaw_rad", np.float64),  # measured relative heading (absent: NaN)
        ("ridge", np.bool_),  # a heading factor that also fixes the position across a ridge
        ("dx_m", np.float64),  # measured relative position (absent: NaN)
        ("dy_m", np.float64),
        ("sigma_across_m", np.float64),  # the registration's sigma across its ridge (absent: NaN)
        ("ridge_yaw_rad", np.float64),  # the ridge's direction, match frame (absent: NaN)
    ]
)

_BOOL_COLUMNS = ("accepted", "heading_only", "ridge")


class ClosureCsvError(FusionSlamError):
    """A ``loop_closures.csv`` is missing, unreadable, lacks a column or holds a bad row."""


def closure_rows(decisions: Iterable[ClosureDecision]) -> list[list]:
    """Verdicts as ``loop_closures.csv`` rows (``accepted`` / ``heading_only`` as 0/1)."""
    out = []
    for d in decisions:
        row = dataclasses.asdict(d)
        for name in _BOOL_COLUMNS:
            row[name] = int(bool(row[name]))
        out.append([row[c] for c in CLOSURE_COLUMNS])
    return out


def write_closures_csv(path: str | Path, decisions: Iterable[ClosureDecision]) -> None:
    """Every proposal with its verdict, as one file written atomically."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(CLOSURE_COLUMNS)
        writer.writerows(closure_rows(decisions))


def closure_from_row(row: Mapping[str, str | None]) -> ClosureDecision:
    """One ``csv.DictReader`` row as a :class:`ClosureDecision`; ``ValueError`` / ``TypeError``
    for a bad cell."""

    def num(key: str) -> float:
        value = row.get(key)
        return float(value) if value not in (None, "") else float("nan")

    def flag(key: str) -> bool:  # an optional 0/1 column (absent: False)
        return str(row.get(key, "0")).strip().lower() in ("1", "true")

    accepted = str(row["accepted"]).strip().lower()
    if accepted not in ("0", "1", "true", "false"):
        raise ValueError(f"accepted must be 0/1, got {row['accepted']!r}")
    return ClosureDecision(
        query=int(row["query"]),
        match=int(row["match"]),
        query_t_us=int(row["query_t_us"]),
        match_t_us=int(row["match_t_us"]),
        score=num("score"),
        accepted=accepted in ("1", "true"),
        reason=row.get("reason") or "",
        fitness=num("fitness"),
        rmse_m=num("rmse_m"),
        dx_m=num("dx_m"),
        dy_m=num("dy_m"),
        dyaw_rad=num("dyaw_rad"),
        correction_m=num("correction_m"),
        ambiguity=num("ambiguity"),
        heading_only=flag("heading_only"),
        ridge=flag("ridge"),
        sigma_across_m=num("sigma_across_m"),
        sigma_along_m=num("sigma_along_m"),
        ridge_yaw_rad=num("ridge_yaw_rad"),
        sigma_yaw_rad=num("sigma_yaw_rad"),
        yaw_spread_rad=num("yaw_spread_rad"),
    )


def read_closures_csv(path: str | Path) -> list[ClosureDecision]:
    """``loop_closures.csv`` -> :class:`ClosureDecision` list; :class:`ClosureCsvError` naming
    the file (and the line of a bad row)."""
    path = Path(path)
    if not path.is_file():
        raise ClosureCsvError(f"missing loop-closure table: {path}")
    out: list[ClosureDecision] = []
    try:
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            missing = [c for c in REQUIRED_COLUMNS if c not in (reader.fieldnames or ())]
            if missing:
                raise ClosureCsvError(f"{path}: missing columns {missing}")
            for lineno, row in enumerate(reader, 2):
                try:
                    out.append(closure_from_row(row))
                except (TypeError, ValueError) as exc:
                    raise ClosureCsvError(f"{path}:{lineno}: bad row ({exc})") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ClosureCsvError(f"cannot read {path}: {exc}") from None
    return out


__all__ = [
    "CLOSURE_COLUMNS",
    "CLOSURE_DTYPE",
    "REQUIRED_COLUMNS",
    "ClosureCsvError",
    "closure_from_row",
    "closure_rows",
    "read_closures_csv",
    "write_closures_csv",
]
