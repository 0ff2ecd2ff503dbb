"""The KAN Policy paper's Push-T numbers (Tables I-III) and headline claims, as shipped data.

``paper_tables.json`` (package data) is a transcription of the paper's tables: success in %, time
in s, Cur and DSJ as printed, times the table's ``cur_scale`` / ``dsj_scale`` (Push-T's Cur is
printed in 1/m although Push-T is a pixel task). Compare with our numbers on relative improvements
only: absolute Cur and DSJ depend on units and conventions the paper does not state.
"""

from __future__ import annotations

import json
from functools import cache
from importlib.resources import files
from typing import Any

PUSHT_TABLE_I_KEY = "Push-T (ph)"
#: The paper's column names -> our metric names (``kan_policy.agents.evaluation.protocol``).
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


@cache
def _tables() -> dict[str, Any]:
    return json.loads(files(__package__).joinpath("paper_tables.json").read_text())


def _scaled(row: dict[str, Any], cur_scale: float, dsj_scale: float) -> dict[str, float]:
    scale = {"cur": cur_scale, "dsj": dsj_scale}
    values = {}
    for column, metric in PAPER_METRICS.items():
        cell = row[column]
        mean = cell["mean"] if isinstance(cell, dict) else cell
        values[metric] = float(mean) * scale.get(column, 1.0)
    return values


def paper_table_i_pusht() -> dict[str, dict[str, float]]:
    """Table I, Push-T: method (``"DP-C"``, ``"KP-C"``, ...) -> metric -> mean over seeds."""
    table = _tables()["table_I_simulation"][PUSHT_TABLE_I_KEY]
    return {
        method: _scaled(row, table["cur_scale"], table["dsj_scale"])
        for method, row in table["rows"].items()
    }


def paper_table_iii() -> dict[str, dict[str, float]]:
    """Table III (module ablation, Push-T presumably): method -> metric -> value (Cur in 1/m)."""
    table = _tables()["table_III_module_ablation"]
    return {method: _scaled(row, 1.0, table["dsj_scale"]) for method, row in table["rows"].items()}


def paper_table_ii() -> dict[str, dict[str, float]]:
    """Table II (Group-KAN on BET, IBC and DP-C; Push-T presumably): method -> metric -> value."""
    table = _tables()["table_II_group_kan_generalization"]
    return {method: _scaled(row, 1.0, table["dsj_scale"]) for method, row in table["rows"].items()}


#: The paper's tables a comparison can reproduce -> the task family their rows are on here.
PAPER_TABLE_FAMILIES = {"I": "pusht", "II": "pusht", "III": "pusht"}


def paper_table_rows(table: str) -> dict[str, dict[str, float]]:
    """The paper's Push-T rows of ``table`` (``"I"``, ``"II"`` or ``"III"``): method -> metrics.

    Raises:
        ValueError: Another table name (the message lists the valid ones).
    """
    readers = {"I": paper_table_i_pusht, "II": paper_table_ii, "III": paper_table_iii}
    if table not in readers:
        raise ValueError(f"paper table must be one of {list(readers)}, got {table!r}")
    return readers[table]()


def paper_claims() -> dict[str, float]:
    """The paper's average relative improvements over its simulation tasks, % (KP vs DP)."""
    return dict(_tables()["headline_claims"]["simulation_avg_improvement_pct"])
