"""Pairwise relations of lanes in the lane graph (successor, neighbour, ...), as a dense table."""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from scipy import sparse

from arma.data.scene import IdLists, Scene


class Relation(IntEnum):
    """How lane b relates to lane a, for an agent bound to a at one frame and to b at the next.

    Where several hold, the lowest code wins.
    """

    SAME = 0
    SUCCESSOR = 1  # b is an exit of a (or a an entry of b)
    NEIGHBOUR = 2  # b is a left / right same-direction neighbour of a
    SUCCESSOR2 = 3  # b is an exit of an exit of a
    DIAGONAL = 4  # b is a neighbour's exit or an exit's neighbour
    SIBLING = 5  # a and b share an entry or an exit (a fork or a merge)
    PREDECESSOR = 6  # b is an entry of a (driving backwards along the graph)
    NONE = 7  # unrelated: a jump
    OFF_LANE = 8  # to or from the "no lane" state


def _adjacency(lists: IdLists, rows: np.ndarray, sorted_ids: np.ndarray, order: np.ndarray) -> sparse.csr_matrix:
    """Bool [L, L] adjacency among the lanes ``rows`` (map feature indices) from id lists."""
    num = rows.shape[0]
    counts = lists.offsets[rows + 1] - lists.offsets[rows]  # [L]
    src = np.repeat(np.arange(num), counts)  # [E]
    first = np.repeat(lists.offsets[rows] - np.cumsum(counts) + counts, counts)  # [E]
    flat = lists.ids[first + np.arange(src.shape[0])]  # [E], target ids
    if num == 0:
        return sparse.csr_matrix((0, 0), dtype=bool)
    pos = np.clip(np.searchsorted(sorted_ids, flat), 0, num - 1)
    hit = sorted_ids[pos] == flat
    dst = order[pos[hit]]
    return sparse.csr_matrix((np.ones(int(hit.sum()), bool), (src[hit], dst)), shape=(num, num))


def lane_relations(scene: Scene, rows: np.ndarray) -> np.ndarray:
    """Relation codes int8 [L+1, L+1] among the lanes ``rows`` [L]; index L is the "no lane" state."""
    num = rows.shape[0]
    ids = scene.map_id[rows]
    order = np.argsort(ids)
    sorted_ids = ids[order]
    succ = _adjacency(scene.map_exit, rows, sorted_ids, order)
    succ = (succ + _adjacency(scene.map_entry, rows, sorted_ids, order).T).astype(bool)
    neigh = _adjacency(scene.map_left, rows, sorted_ids, order) + _adjacency(scene.map_right, rows, sorted_ids, order)
    neigh = (neigh + neigh.T).astype(bool)
    layers = [  # lowest priority first: later layers overwrite
        (Relation.PREDECESSOR, succ.T),
        (Relation.SIBLING, succ.T @ succ + succ @ succ.T),
        (Relation.DIAGONAL, neigh @ succ + succ @ neigh),
        (Relation.SUCCESSOR2, succ @ succ),
        (Relation.NEIGHBOUR, neigh),
        (Relation.SUCCESSOR, succ),
    ]
    rel = np.full((num + 1, num + 1), Relation.NONE, np.int8)
    for code, adj in layers:
        a, b = sparse.csr_matrix(adj).nonzero()
        rel[a, b] = code
    rel[num, :] = Relation.OFF_LANE
    rel[:, num] = Relation.OFF_LANE
    rel[np.arange(num + 1), np.arange(num + 1)] = Relation.SAME
    return rel
