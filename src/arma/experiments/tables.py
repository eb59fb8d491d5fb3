"""Build the paper's tables from the evaluation runs found under a folder, and write them as Markdown, LaTeX and
JSON: ours (mean ± std over seeds, 95 % bootstrap interval over scenes for the decision metrics) beside the
paper's, the runs and scenes behind each cell and the run directories it came from. A cell without runs is
``missing``, never a number."""

from __future__ import annotations

import json
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from arma.experiments.bootstrap import DECISION_KEYS, Interval, decision_interval, scene_columns
from arma.experiments.records import EvalRun, Found, ModelKind
from arma.experiments.table_specs import Column, PerClassTable, Table
from arma.utils.atomic import write_bytes_atomic

MISSING = "missing"


@dataclass
class Cell:
    """One number of a table: over the runs of its row (one per seed)."""

    mean: float | None = None
    std: float | None = None
    runs: int = 0
    scenes: int = 0
    interval: Interval | None = None

    def text(self, digits: int, latex: bool = False) -> str:
        if self.mean is None:
            return MISSING
        pm = r" $\pm$ " if latex else " ± "
        out = f"{self.mean:.{digits}f}"
        if self.std is not None:
            out += f"{pm}{self.std:.{digits}f}"
        if self.interval is not None:
            out += f" [{self.interval.low:.{digits}f}, {self.interval.high:.{digits}f}]"
        return out


@dataclass
class BuiltRow:
    label: tuple[str, ...]
    cells: dict[str, Cell]
    paper: dict[str, float]
    sources: list[str] = field(default_factory=list)


@dataclass
class BuiltTable:
    name: str
    title: str
    label_headers: tuple[str, ...]
    columns: tuple[Column, ...]
    rows: list[BuiltRow]
    notes: list[str] = field(default_factory=list)
    data: str = ""                    # the dataset (data.name) of every run behind the table


def _value(run: EvalRun, key: str) -> float | None:
    if key == "hours_per_epoch":
        seconds = (run.train_metrics.get("fit") or {}).get("train/epoch_seconds")
        return None if seconds is None else float(seconds) / 3600
    value = run.metrics.get(key)
    return None if value is None else float(value)


def _cell(runs: Sequence[EvalRun], key: str, task: str, target: str | None = None) -> Cell:
    """The mean over the runs that report ``key`` (std with two or more), with the decision bootstrap."""
    metric = key if target is None else f"{key}/{target}"
    values = [v for v in (_value(r, metric) for r in runs) if v is not None]
    if not values:
        return Cell()
    cell = Cell(statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else None, len(values))
    if task == "decision" and key in DECISION_KEYS and all(r.scenes for r in runs):
        columns = [scene_columns(r.scenes, target) for r in runs]
        cell.scenes = len(columns[0]["key"])
        bounds = decision_interval(columns)
        cell.interval = None if bounds is None else bounds[key]
    else:  # a decision run's items include its counterfactual targets: its scenes are the listed ones
        counts = [r.metrics["scenes"] if task == "decision" and "scenes" in r.metrics else
                  r.metrics.get("eval_scenes_this_run", 0) + r.metrics.get("eval_scenes_resumed", 0) for r in runs]
        cell.scenes = int(min(counts)) if counts else 0
    return cell


def _runs(found: Found, task: str, kind: ModelKind, data: str) -> list[EvalRun]:
    return [r for r in found.runs if r.task == task and r.data == data and r.is_kind(kind)]


def build_table(spec: Table, found: Found, data: str) -> BuiltTable:
    rows = []
    for row in spec.rows:
        runs = _runs(found, spec.task, row.kind, data)
        rows.append(BuiltRow(row.label, {c.key: _cell(runs, c.key, spec.task) for c in spec.columns},
                             dict(row.paper), [str(r.path) for r in runs]))
    return BuiltTable(spec.name, spec.title, spec.label_headers, spec.columns, rows, _notes(found, spec.task), data)


def build_per_class(spec: PerClassTable, found: Found, data: str) -> BuiltTable:
    with_runs, without_runs = (_runs(found, "decision", k, data) for k in (spec.with_kind, spec.without_kind))
    columns = (Column("with", "mAP w/ HistMA"), Column("without", "mAP w/o HistMA"), Column("delta", "Δ mAP"))
    rows = []
    for name, label in spec.classes:
        with_cell, without_cell = _cell(with_runs, "map", "decision", name), _cell(without_runs, "map", "decision",
                                                                                    name)
        delta = Cell()
        if with_cell.mean is not None and without_cell.mean is not None:
            delta = Cell(without_cell.mean - with_cell.mean, None, min(with_cell.runs, without_cell.runs),
                         min(with_cell.scenes, without_cell.scenes))
        paper_with, paper_without = spec.paper[name]
        rows.append(BuiltRow((label,), {"with": with_cell, "without": without_cell, "delta": delta},
                             {"with": paper_with, "without": paper_without,
                              "delta": round(paper_without - paper_with, 3)},
                             [str(r.path) for r in (*with_runs, *without_runs)]))
    return BuiltTable(spec.name, spec.title, ("Meta-Action Type",), columns, rows, _notes(found, "decision"), data)


def _notes(found: Found, task: str) -> list[str]:
    notes = [f"duplicate ignored: {drop.path} (kept the newer {keep.path})"
             for drop, keep in found.duplicates if drop.task == task]
    notes += [f"unreadable: {path} ({why})" for path, why in found.unreadable]
    return notes


def build_tables(specs: Sequence[Table | PerClassTable], found: Found, data: str) -> list[BuiltTable]:
    return [build_per_class(s, found, data) if isinstance(s, PerClassTable) else build_table(s, found, data)
            for s in specs]


def _paper_text(value: float | None) -> str:
    """The paper's number as the paper prints it (its own digits)."""
    return "–" if value is None else f"{value:g}"


def _counts(row: BuiltRow) -> tuple[int, int]:
    cells = [c for c in row.cells.values() if c.mean is not None]
    return (max((c.runs for c in cells), default=0), max((c.scenes for c in cells), default=0))


def markdown(table: BuiltTable) -> str:
    """The table in the paper's layout, ours then the paper's numbers, then runs / scenes and the sources."""
    heads = [*table.label_headers, *(c.header for c in table.columns), *(f"paper {c.header}" for c in table.columns),
             "runs", "scenes"]
    lines = [f"### {table.name}: {table.title}", "", "| " + " | ".join(heads) + " |",
             "|" + "---|" * len(heads)]
    for row in table.rows:
        runs, scenes = _counts(row)
        values = [row.cells[c.key].text(c.digits) for c in table.columns]
        paper = [_paper_text(row.paper.get(c.key)) for c in table.columns]
        lines.append("| " + " | ".join([*row.label, *values, *paper, str(runs), str(scenes)]) + " |")
    lines += ["", "Runs behind each row:"]
    for row in table.rows:
        lines.append(f"- {' / '.join(row.label)}: " + (", ".join(f"`{s}`" for s in row.sources) or MISSING))
    lines += [f"- {note}" for note in table.notes]
    return "\n".join(lines) + "\n"


def latex(table: BuiltTable) -> str:
    """A booktabs tabular: ours (± std over seeds) with the paper's number in parentheses."""
    n = len(table.label_headers) + len(table.columns)
    body = [r"\begin{tabular}{@{}" + "l" * n + "@{}}", r"\toprule",
            " & ".join([*table.label_headers, *(c.header for c in table.columns)]) + r" \\ \midrule"]
    for row in table.rows:
        cells = []
        for c in table.columns:
            cell = row.cells[c.key]
            ours = cell.text(c.digits, latex=True).split(" [")[0]
            cells.append(f"{ours} ({_paper_text(row.paper.get(c.key))})")
        label = [s.replace("✗", r"\ding{55}").replace("✓", r"\ding{51}") for s in row.label]
        body.append(" & ".join([*label, *cells]) + r" \\")
    body[-1] += r" \bottomrule"
    body.append(r"\end{tabular}")
    return f"% {table.name}: {table.title} (ours, paper in parentheses)\n" + "\n".join(body) + "\n"


def as_json(table: BuiltTable) -> dict[str, Any]:
    return {"name": table.name, "title": table.title, "data": table.data, "notes": table.notes,
            "rows": [{"label": list(r.label), "sources": r.sources, "paper": r.paper,
                      "cells": {k: {"mean": c.mean, "std": c.std, "runs": c.runs, "scenes": c.scenes,
                                    "interval": None if c.interval is None else [c.interval.low, c.interval.high]}
                                for k, c in r.cells.items()}} for r in table.rows]}


def write_tables(tables: Sequence[BuiltTable], out: Path, root: Path, caption: str | None = None) -> dict[str, Path]:
    """tables.md, tables.tex and tables.json under ``out`` (written atomically); ``caption`` goes under the title."""
    note = f"**{caption}**\n\n" if caption else ""
    data = sorted({t.data for t in tables if t.data})
    where = f"the {', '.join(f'`{d}`' for d in data)} runs" if data else "the runs"
    md = f"# Tables from {where} under `{root}`\n\n{note}" + "\n".join(markdown(t) for t in tables)
    tex = "\n".join(latex(t) for t in tables)
    paths = {"md": out / "tables.md", "tex": out / "tables.tex", "json": out / "tables.json"}
    write_bytes_atomic(paths["md"], md.encode())
    write_bytes_atomic(paths["tex"], tex.encode())
    write_bytes_atomic(paths["json"], (json.dumps([as_json(t) for t in tables], indent=1) + "\n").encode())
    return paths
