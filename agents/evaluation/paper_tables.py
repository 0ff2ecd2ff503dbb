"""The KAN Policy paper's Tables I-IV and headline claims, as shipped data.

``paper_tables.json`` (package data) is a transcription of the paper's tables (see its
``conventions``): success in %, time in s, Cur and DSJ as printed; times a column's ``cur_scale``
/ ``dsj_scale`` they are in 1/m and dimensionless (Push-T's Cur is printed in 1/m although Push-T
is a pixel task). Table I has one column per simulation task and data kind (``"Lift (ph)"``,
``"Lift (mh)"``, ...; Kitchen's has Succ-1..5 instead of success), Table IV one per real-world
RM65 task; Tables II and III are on one task the paper does not name, transcribed as a Table I
column (their ``task`` entry begins with its name). Tasks say which column they are
(``TaskSpec.paper_columns``). Compare with our numbers on relative improvements only: absolute
Cur and DSJ depend on units and conventions the paper does not state.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from importlib.resources import files
from typing import Any

from kan_policy.agents.evaluation.protocol import level_metric

#: The paper's column names -> our metric names (``kan_policy.agents.evaluation.protocol``);
#: ``succ_<k>_pct`` (Kitchen's Succ-k) -> the level metric ``succ_<k>``.
PAPER_METRICS = {
    "succ_pct": "success",
    "time_s": "execution_time",
    "cur": "curvature",
    "dsj": "dsj",
}
#: The paper's headline claims -> the metrics whose relative improvement tests them
#: ("smoothness" is read as the mean of the Cur and DSJ improvements: the paper does not say).
CLAIM_METRICS = {
    "success": ("success",),
    "time": ("execution_time",),
    "smoothness": ("curvature", "dsj"),
}
#: The ``headline_claims`` entry each table's rows are claimed under, and what it averages over.
#: The simulation averages leave out Kitchen (its success improvement is 6.06 % over Table I's
#: other columns), whose own claims are on Succ-5; Tables II and III have none of their own.
TABLE_CLAIMS = {
    "I": "simulation_avg_improvement_pct",
    "II": "simulation_avg_improvement_pct",
    "III": "simulation_avg_improvement_pct",
    "IV": "real_world_avg_improvement_pct",
}
COLUMN_CLAIMS = {("I", "Kitchen (ph)"): "kitchen_task5"}
CLAIM_SCOPES = {
    "simulation_avg_improvement_pct": "averages over its simulation tasks",
    "real_world_avg_improvement_pct": "averages over its real-world tasks",
    "kitchen_task5": "Kitchen improvements (success: Succ-5)",
}
_TABLE_PREFIX = "table_"  # the JSON's tables: "table_<name>_<description>"
_DEFAULT_DATA = "ph"  # Table I's default data kind (proficient human), not named in titles


@dataclass(frozen=True)
class PaperColumn:
    """One column of one of the paper's tables, in our metrics and units.

    Attributes:
        table: Table name (``"I"``..``"IV"``).
        name: Column name in the paper's data (``"Lift (mh)"``, ``"Push Cup"``).
        cur_scale: Printed Cur x ``cur_scale`` = Cur in 1/m.
        dsj_scale: Printed DSJ x ``dsj_scale`` = DSJ.
        rows: Method label (``"DP-C"``) -> metric (``"success"``, ``"succ_5"``, ...) -> mean over
            the paper's seeds: success in %, time in s, Cur in 1/m, DSJ dimensionless.
    """

    table: str
    name: str
    cur_scale: float
    dsj_scale: float
    rows: dict[str, dict[str, float]]

    @property
    def title(self) -> str:
        """How reports name the column: the paper's task, with its data kind unless ph."""
        return column_title(self.name)

    @property
    def claims_key(self) -> str:
        """The ``headline_claims`` entry its rows are claimed under."""
        return COLUMN_CLAIMS.get((self.table, self.name), TABLE_CLAIMS[self.table])


@cache
def _tables() -> dict[str, Any]:
    return json.loads(files(__package__).joinpath("paper_tables.json").read_text())


def _table_entries() -> dict[str, dict[str, Any]]:
    """Table name -> its JSON entry (``"table_IV_real_world_rm65"`` -> ``"IV"``)."""
    return {
        key.removeprefix(_TABLE_PREFIX).split("_")[0]: value
        for key, value in _tables().items()
        if key.startswith(_TABLE_PREFIX)
    }


#: The paper's tables, in order.
PAPER_TABLES: tuple[str, ...] = tuple(_table_entries())


def _entry(table: str) -> dict[str, Any]:
    entries = _table_entries()
    if table not in entries:
        raise ValueError(f"paper table must be one of {list(entries)}, got {table!r}")
    return entries[table]


def _has_columns(entry: dict[str, Any]) -> bool:
    return "rows" not in entry


def column_title(column: str) -> str:
    """``"Push-T (ph)"`` -> ``"Push-T"``; ``"Lift (mh)"`` and ``"Push Cup"`` as they are."""
    task, _, kind = column.partition(" (")
    return task if kind == f"{_DEFAULT_DATA})" else column


def paper_columns(table: str) -> tuple[str, ...]:
    """The column names of ``table``, in the paper's order (Tables II, III: their one task).

    Raises:
        ValueError: An unknown table (the message lists the tables).
    """
    entry = _entry(table)
    if _has_columns(entry):
        return tuple(entry)
    (column,) = (c for c in paper_columns("I") if entry["task"].startswith(c))
    return (column,)


def _metric(name: str) -> str:
    """Our metric of a paper column name (``"succ_3_pct"`` -> ``"succ_3"``)."""
    if name in PAPER_METRICS:
        return PAPER_METRICS[name]
    level = name.removeprefix("succ_").removesuffix("_pct")
    if level != name and level.isdigit():
        return level_metric(int(level))
    raise ValueError(f"paper_tables.json: unknown column {name!r}")


def _scaled(row: dict[str, Any], cur_scale: float, dsj_scale: float) -> dict[str, float]:
    """One method's row in our metrics: Cur and DSJ times their scales."""
    scale = {"cur": cur_scale, "dsj": dsj_scale}
    values = {}
    for name, cell in row.items():
        mean = cell["mean"] if isinstance(cell, dict) else cell
        values[_metric(name)] = float(mean) * scale.get(name, 1.0)
    return values


def paper_column(table: str, column: str | None = None) -> PaperColumn:
    """Column ``column`` of the paper's ``table`` (``None``: its first, Table I's Push-T).

    Raises:
        ValueError: An unknown table or column (the message lists the valid ones).
    """
    entry = _entry(table)
    names = paper_columns(table)
    column = names[0] if column is None else column
    if column not in names:
        raise ValueError(f"paper Table {table} has no column {column!r}; its columns: {names}")
    if _has_columns(entry):
        entry = entry[column]
        cur_scale = float(entry["cur_scale"])
    else:  # printed in 1/m (Table II's BET Cur as printed)
        cur_scale = 1.0
    dsj_scale = float(entry["dsj_scale"])
    rows = {m: _scaled(row, cur_scale, dsj_scale) for m, row in entry["rows"].items()}
    return PaperColumn(table, column, cur_scale, dsj_scale, rows)


def paper_table_rows(table: str, column: str | None = None) -> dict[str, dict[str, float]]:
    """The paper's rows of one column of ``table``: method -> metric -> value (our units).

    Raises:
        ValueError: An unknown table or column (the message lists the valid ones).
    """
    return paper_column(table, column).rows


def paper_claims(claims_key: str = TABLE_CLAIMS["I"]) -> dict[str, float]:
    """The paper's average relative improvements (KP vs DP) of one ``headline_claims`` entry, %.

    Raises:
        ValueError: An unknown entry (the message lists them).
    """
    claims = _tables()["headline_claims"]
    if claims_key not in claims:
        raise ValueError(f"paper claims must be one of {list(claims)}, got {claims_key!r}")
    return dict(claims[claims_key])
