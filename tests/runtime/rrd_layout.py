"""Read a recording's layout and entities back with Rerun's own reader (``rerun.chunk``).

A ``.rrd`` holds the recording's data and the blueprint the process sent with it (a store of
its own). :func:`views` gives each view's class, title and contents query as stored;
:func:`entities` the entity paths the recording logged; :func:`shown` which of those a query
selects, by the query language of Rerun's view contents (``+ path``/``path``: that entity,
``path/**``: it and everything under it, ``- ...``: taken out again).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rerun.chunk import RrdReader


def _rows(reader: RrdReader, store: Any) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        row = out.setdefault(str(chunk.entity_path), {})
        for n, name in enumerate(batch.schema.names):
            values = batch.column(n).to_pylist()
            if values and values[-1] is not None:
                row[name] = values[-1]
    return out


def views(path: Path) -> dict[str, tuple[str, tuple[str, ...]]]:
    """Per view title: its class (``TimeSeries``, ...) and its contents query, from the one
    blueprint stored in ``path``."""
    reader = RrdReader(path)
    stores = reader.blueprints()
    assert len(stores) == 1, f"{path}: expected one blueprint, got {len(stores)}"
    rows = _rows(reader, stores[0])
    out = {}
    for entity, row in rows.items():
        if "ViewBlueprint:display_name" not in row:
            continue
        query = rows[f"{entity}/ViewContents"]["ViewContents:query"]
        name = row["ViewBlueprint:display_name"][0]
        assert name not in out, f"{path}: two views named {name!r}"
        out[name] = (row["ViewBlueprint:class_identifier"][0], tuple(query))
    return out


def time_axes(path: Path) -> dict[str, dict[str, Any]]:
    """Per view title: the fields of its stored ``TimeAxis`` (``view_range``, ``link``), for the
    views that set one."""
    reader = RrdReader(path)
    rows = _rows(reader, reader.blueprints()[0])
    return {
        row["ViewBlueprint:display_name"][0]: {
            k.removeprefix("TimeAxis:"): v
            for k, v in rows.get(f"{entity}/TimeAxis", {}).items()
            if k.startswith("TimeAxis:")
        }
        for entity, row in rows.items()
        if "ViewBlueprint:display_name" in row and f"{entity}/TimeAxis" in rows
    }


def chunk_counts(path: Path) -> dict[str, int]:
    """Per entity path, how many chunks of the recording of ``path`` hold its data over time
    (its static styles left out)."""
    out: dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        if not chunk.is_static:
            out[str(chunk.entity_path)] = out.get(str(chunk.entity_path), 0) + 1
    return out


def entities(path: Path) -> set[str]:
    """Entity paths the recording of ``path`` logged (data or static styles)."""
    reader = RrdReader(path)
    return {str(c.entity_path) for c in reader.stream()} - {"/__properties"}


def _matches(rule: str, entity: str) -> bool:
    if rule.endswith("/**"):
        base = rule[: -len("/**")]
        return entity == base or entity.startswith(base + "/")
    return entity == rule


def shown(query: tuple[str, ...], logged: set[str]) -> set[str]:
    """The entities of ``logged`` that ``query`` selects."""
    rules = [r.strip() for q in query for r in q.splitlines() if r.strip()]
    assert not any("$origin" in r for r in rules), f"expected absolute paths, got {rules}"
    include = [r.removeprefix("+").strip() for r in rules if not r.startswith("-")]
    exclude = [r.removeprefix("-").strip() for r in rules if r.startswith("-")]
    return {
        e
        for e in logged
        if any(_matches(r, e) for r in include) and not any(_matches(r, e) for r in exclude)
    }


def series(path: Path, entity: str, column: str = "Scalars:scalars") -> list[tuple[int, Any]]:
    """``(cycle, values)`` of each row of ``column`` of ``entity``, in cycle order (stable)."""
    reader = RrdReader(path)
    out = []
    for chunk in reader.stream():
        if str(chunk.entity_path) != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        cycles = batch.column(names.index("cycle")).to_pylist()
        values = batch.column(names.index(column)).to_pylist()
        out += list(zip(cycles, values, strict=True))
    return sorted(out, key=lambda row: row[0])


def _column(path: Path, entity: str, column: str) -> list[tuple[int, str]]:
    """``(cycle, value)`` of the first value of ``column`` in each row of ``entity``."""
    return [(c, v[0]) for c, v in series(path, entity, column)]


def state_changes(path: Path, entity: str) -> list[tuple[int, str]]:
    """``(cycle, state)`` of the ``StateChange`` rows of ``entity``."""
    return _column(path, entity, "StateChange:state")


def text_lines(path: Path, entity: str) -> list[tuple[int, str]]:
    """``(cycle, text)`` of the ``TextLog`` rows of ``entity``, in cycle order (stable)."""
    return _column(path, entity, "TextLog:text")
