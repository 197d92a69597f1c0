"""Graph edit distance between scene graphs, and the paper's similarity.

Edit operations cost 1 each: inserting or deleting a vertex or an edge, relabelling a
vertex. Three ways to compute it, `graph_edit_distance` choosing:

- `identity_ged` (fast, exact): when every label occurs at most once in one graph and
  relabelling is not allowed (`relabel_cost=None`, our default). In our scene graphs a
  label names an object's goal identity, so turning one object into another is meaningless;
  with relabelling forbidden, mapping each vertex to the vertex of the same label is
  optimal (mapping a pair never costs more than deleting one and inserting the other: it
  saves those two operations and at most converts incident edge deletions into mismatches),
  so the distance is the symmetric difference of vertices and edges. Linear time.
- `astar_ged`: networkx's exact search (A*-based), under either cost model, for small
  graphs (it grows exponentially) and as the reference in tests.
- `upper_bound_ged`: networkx's anytime optimiser, stopped after `time_limit` seconds; an
  upper bound for large graphs when relabelling is allowed.

Similarity y = exp(-GED / ((|G1| + |G2|) / 2)), as in the paper (section 3.3).
"""

from __future__ import annotations

import math
import time

import networkx as nx

FORBIDDEN = 1e6  # cost standing for "not allowed" in networkx's search
ASTAR_MAX_NODES = 10


def _labels(g):
    return [d.get("label") for _, d in g.nodes(data=True)]


def identity_applicable(g1: nx.Graph, g2: nx.Graph) -> bool:
    """True when one of the graphs has unique labels (the other may repeat labels that the
    first does not have: those vertices can only be inserted or deleted)."""
    l1, l2 = _labels(g1), _labels(g2)
    shared = set(l1) & set(l2)
    return all(l1.count(x) == 1 and l2.count(x) == 1 for x in shared)


def identity_ged(g1: nx.Graph, g2: nx.Graph) -> float:
    if not identity_applicable(g1, g2):
        raise ValueError("identity_ged needs labels shared by both graphs to be unique in each")
    shared = set(_labels(g1)) & set(_labels(g2))
    key1 = {n: (d["label"] if d["label"] in shared else ("g1", n)) for n, d in g1.nodes(data=True)}
    key2 = {n: (d["label"] if d["label"] in shared else ("g2", n)) for n, d in g2.nodes(data=True)}
    nodes = len(g1) + len(g2) - 2 * len(shared)
    e1 = {frozenset((key1[u], key1[v])) for u, v in g1.edges()}
    e2 = {frozenset((key2[u], key2[v])) for u, v in g2.edges()}
    return float(nodes + len(e1 ^ e2))


def _costs(relabel_cost):
    def subst(a, b):
        if a.get("label") == b.get("label"):
            return 0.0
        return FORBIDDEN if relabel_cost is None else float(relabel_cost)

    return subst


def astar_ged(g1: nx.Graph, g2: nx.Graph, relabel_cost: float | None = None, timeout: float | None = None) -> float:
    value = nx.graph_edit_distance(g1, g2, node_subst_cost=_costs(relabel_cost), timeout=timeout)
    return float(value)


def upper_bound_ged(g1: nx.Graph, g2: nx.Graph, relabel_cost: float | None = None, time_limit: float = 0.5) -> float:
    best = math.inf
    start = time.perf_counter()
    for value in nx.optimize_graph_edit_distance(g1, g2, node_subst_cost=_costs(relabel_cost)):
        best = min(best, float(value))
        if time.perf_counter() - start > time_limit:
            break
    return best


def graph_edit_distance(g1: nx.Graph, g2: nx.Graph, relabel_cost: float | None = None) -> tuple[float, str]:
    """(GED, which method gave it): identity when it is exact, else A* for small graphs,
    else an anytime upper bound."""
    if relabel_cost is None and identity_applicable(g1, g2):
        return identity_ged(g1, g2), "identity"
    if max(len(g1), len(g2)) <= ASTAR_MAX_NODES:
        return astar_ged(g1, g2, relabel_cost, timeout=5.0), "astar"
    return upper_bound_ged(g1, g2, relabel_cost), "upper_bound"


def similarity_from_ged(ged: float, n1: int, n2: int) -> float:
    return float(math.exp(-ged / ((n1 + n2) / 2.0)))


def ged_similarity(g1: nx.Graph, g2: nx.Graph) -> float:
    """The similarity Algorithm 2 maximises, from exact graph edit distance."""
    ged, _ = graph_edit_distance(g1, g2)
    return similarity_from_ged(ged, len(g1), len(g2))
