"""The paper's Table 2: per world and criterion, the metrics at the step the criterion fired.

Rows come from replaying each run's ``steps.jsonl`` with the criteria (replay equals online,
see :mod:`slamstop.stopping`), so a table can be rebuilt from run folders at any time:

* :func:`trigger_row` turns one trigger into a flat row (one per world, seed and criterion);
* :func:`rows_from_records` replays a run's records;
* :func:`aggregate` groups rows by world and criterion: mean ± std over seeds, ordered by time,
  never-fired criteria last with time ∞ (as in the paper);
* :func:`format_markdown`, :func:`format_latex`, :func:`write_csv` write them.

Map error (``map_rmse_m``, ``map_max_m``): RMSE and maximum, over the occupied cells of the
estimated map, of the distance to the nearest true obstacle (computed by the experiment code
from the simulator's ground truth and stored in each record's ``truth``).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..io.atomic import write_text_atomic
from ..stopping import StepRecord, replay
from ..stopping.monitor import Trigger

__all__ = ["COLUMNS", "TRUTH_KEYS", "trigger_row", "rows_from_records", "aggregate", "AggregateRow",
           "format_markdown", "format_latex", "write_csv", "read_csv"]

#: The record's ``truth`` keys the table reads (missing keys give NaN).
TRUTH_KEYS = {"coverage": "coverage", "map_rmse_m": "map_rmse_m", "map_max_m": "map_max_m", "ate_rmse_m": "ate_rmse_m",
              "false_closures": "false_closures"}

#: Flat row columns: identification, then the metrics at the trigger.
COLUMNS = ["world", "seed", "criterion", "fired", "step", "time_s", "area_m2", "coverage_pct",
           "map_rmse_m", "map_max_m", "ate_rmse_m", "nodes", "degree", "optimizations", "d_opt", "false_closures"]

#: Metric columns of the table: (column, header, decimals).
METRICS = [
    ("time_s", "Time (s)", 0), ("area_m2", "Area (m²)", 2), ("coverage_pct", "Coverage (%)", 2),
    ("map_rmse_m", "Map RMSE (m)", 2), ("map_max_m", "Map max (m)", 2), ("ate_rmse_m", "ATE (m)", 3),
    ("nodes", "n", 0), ("degree", "d", 2), ("optimizations", "Opt.", 1), ("d_opt", "D-opt", 2),
]


def _nan(x: Any) -> float:
    return float("nan") if x is None else float(x)


def trigger_row(world: str, seed: int, trigger: Trigger) -> dict[str, Any]:
    """One flat row for the table from a trigger (NaN metrics when it never fired)."""
    row: dict[str, Any] = {"world": world, "seed": int(seed), "criterion": trigger.criterion, "fired": trigger.fired}
    rec = trigger.snapshot
    if rec is None:
        row.update({c: float("nan") for c in COLUMNS[4:]})
        return row
    truth = rec.truth or {}
    cov = truth.get(TRUTH_KEYS["coverage"])
    row.update({
        "step": rec.step, "time_s": rec.time_s, "area_m2": rec.known_area_m2,
        "coverage_pct": _nan(None if cov is None else 100.0 * cov),
        "map_rmse_m": _nan(truth.get(TRUTH_KEYS["map_rmse_m"])), "map_max_m": _nan(truth.get(TRUTH_KEYS["map_max_m"])),
        "ate_rmse_m": _nan(truth.get(TRUTH_KEYS["ate_rmse_m"])),
        "nodes": rec.nodes, "degree": 2.0 * rec.edges / rec.nodes if rec.nodes else float("nan"),
        "optimizations": rec.optimizations, "d_opt": rec.d_opt,
        "false_closures": _nan(truth.get(TRUTH_KEYS["false_closures"])),
    })
    return row


def rows_from_records(
    world: str, seed: int, records: Iterable[StepRecord], criteria: Sequence[str]
) -> list[dict[str, Any]]:
    """Replay one run's records with the criteria: one row per criterion."""
    return [trigger_row(world, seed, t) for t in replay(records, list(criteria))]


@dataclass
class AggregateRow:
    """One line of the table: a world and a criterion over all seeds."""

    world: str
    criterion: str
    runs: int
    fired: int
    mean: dict[str, float]
    std: dict[str, float]

    @property
    def sort_key(self) -> tuple[float, str]:
        t = self.mean["time_s"] if self.fired else math.inf
        return (t, self.criterion)


def _mean_std(values: list[float]) -> tuple[float, float]:
    vals = [v for v in values if math.isfinite(v)]
    if not vals:
        return float("nan"), float("nan")
    m = math.fsum(vals) / len(vals)
    s = math.sqrt(math.fsum((v - m) ** 2 for v in vals) / (len(vals) - 1)) if len(vals) > 1 else 0.0
    return m, s


def aggregate(rows: Iterable[Mapping[str, Any]]) -> list[AggregateRow]:
    """Group rows by (world, criterion); mean ± std over the seeds where the criterion fired.

    Worlds keep their first-seen order; within a world, criteria are ordered by mean trigger
    time, never-fired ones last.
    """
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((str(r["world"]), str(r["criterion"])), []).append(r)
    out = []
    for (world, crit), rs in groups.items():
        fired = [r for r in rs if _truthy(r["fired"])]
        mean, std = {}, {}
        for col, _, _ in METRICS:
            mean[col], std[col] = _mean_std([_nan(r[col]) if r[col] != "" else float("nan") for r in fired])
        out.append(AggregateRow(world, crit, len(rs), len(fired), mean, std))
    worlds = list(dict.fromkeys(a.world for a in out))
    return sorted(out, key=lambda a: (worlds.index(a.world), a.sort_key))


def _truthy(v: Any) -> bool:
    return v is True or str(v).lower() in ("true", "1")


def _cell(a: AggregateRow, col: str, dec: int, pm: str, inf: str, dash: str) -> str:
    if not a.fired:
        return inf if col == "time_s" else dash
    m, s = a.mean[col], a.std[col]
    if not math.isfinite(m):
        return dash
    text = f"{m:.{dec}f}"
    if a.fired > 1:
        text += f"{pm}{s:.{dec}f}"
    return text


def format_markdown(table: Sequence[AggregateRow]) -> str:
    """The table in Markdown, one block per world; ``k/N`` counts the seeds that fired."""
    head = "| World | Criterion | fired | " + " | ".join(h for _, h, _ in METRICS) + " |"
    sep = "|" + "---|" * (3 + len(METRICS))
    lines = [head, sep]
    for a in table:
        cells = [_cell(a, c, d, " ± ", "∞", "—") for c, _, d in METRICS]
        lines.append(f"| {a.world} | `{a.criterion}` | {a.fired}/{a.runs} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _tex(s: str) -> str:
    return s.replace("\\", r"\textbackslash{}").replace("_", r"\_").replace("%", r"\%").replace("&", r"\&")


def format_latex(table: Sequence[AggregateRow]) -> str:
    """The table as a LaTeX ``tabular`` (booktabs-free, like the paper's)."""
    heads = ["Scenario", "SC", "fired"] + [_tex(h).replace("²", "$^2$") for _, h, _ in METRICS]
    lines = [r"\begin{tabular}{l|l|c|" + "c" * len(METRICS) + "}", " & ".join(heads) + r" \\ \hline"]
    prev = None
    for a in table:
        if prev is not None and a.world != prev:
            lines.append(r"\hline")
        cells = [_cell(a, c, d, r" $\pm$ ", r"$\infty$", "--") for c, _, d in METRICS]
        lines.append(" & ".join([_tex(a.world if a.world != prev else ""), r"\texttt{" + _tex(a.criterion) + "}",
                                 f"{a.fired}/{a.runs}", *cells]) + r" \\")
        prev = a.world
    lines.append(r"\end{tabular}")
    return "\n".join(lines) + "\n"


def write_csv(path: str | os.PathLike[str], rows: Iterable[Mapping[str, Any]]) -> None:
    """``results.csv``: one row per world, seed and criterion (written atomically)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if isinstance(r.get(k), float) and math.isnan(r[k]) else r.get(k)) for k in COLUMNS})
    write_text_atomic(path, buf.getvalue())


def read_csv(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Rows of a ``results.csv`` (numbers as floats, empty cells as NaN)."""
    out = []
    with Path(path).open(newline="") as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = {"world": r["world"], "seed": int(r["seed"]), "criterion": r["criterion"],
                                   "fired": _truthy(r["fired"])}
            for k in COLUMNS[4:]:
                row[k] = float(r[k]) if r[k] != "" else float("nan")
            out.append(row)
    return out
