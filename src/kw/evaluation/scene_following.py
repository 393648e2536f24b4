"""Scene-following: one instruction, two first frames of different arrangements; does the world model move the
cube that stands at the target's place in each frame?

A model that reads the scene moves the named cube from wherever the given frame shows it; one that remembers an
ending moves the same place (or paints the same picture) whatever the frame. The seen-task suite has several
episodes per instruction, each in an arrangement of its own (``kw.simulation.tasks``), so each pair of them is
such a counterfactual: the share of pairs in which *both* videos are judged correct by the anchored judge
(``kw.evaluation.judge``: the moved cubes are exactly the targets, from their places in that episode's given
frame). Pairs are the episodes of one instruction taken in file order, each with the next (cyclically; one pair
for two episodes), so every episode counts twice at most.

Conventions: ``table`` is ``evaluate``'s per-episode table (``reports/evaluate/episodes.csv``): columns
``episode``, ``suite``, ``instruction`` and ``<row>/object_accuracy`` (1.0 / 0.0).
"""

from __future__ import annotations

from typing import Dict, List, Sequence, Tuple

import pandas as pd


def instruction_pairs(table: pd.DataFrame, suite: str) -> List[Tuple[int, int]]:
    """``(i, j)`` row positions of ``table`` pairing the episodes of ``suite`` that share an instruction."""
    part = table[table["suite"] == suite]
    pairs: List[Tuple[int, int]] = []
    for _, group in part.groupby("instruction", sort=True):
        rows = list(group.index)
        if len(rows) == 2:
            pairs.append((rows[0], rows[1]))
        elif len(rows) > 2:
            pairs += [(rows[k], rows[(k + 1) % len(rows)]) for k in range(len(rows))]
    return pairs


def scene_following(table: pd.DataFrame, suite: str, rows: Sequence[str]) -> Dict[str, float]:
    """``{row: share of pairs where both episodes' videos moved exactly the targets}`` over
    :func:`instruction_pairs`, for the ``rows`` the table judged (a row without a verdict is left out);
    ``pairs``: how many pairs there are."""
    pairs = instruction_pairs(table, suite)
    out: Dict[str, float] = {"pairs": len(pairs)}
    for row in rows:
        column = f"{row}/object_accuracy"
        if column not in table or not pairs:
            continue
        both = [float(table.at[i, column] == 1.0 and table.at[j, column] == 1.0) for i, j in pairs]
        out[row] = round(sum(both) / len(both), 6)
    return out
