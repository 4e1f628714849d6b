"""No import circle between production modules (protocol, groundstation, calibration, hil).

Why: two modules that import each other cannot be read, tested or moved alone, and a circle hidden
behind a function-local import still is one. grimp (installed with import-linter) builds the graph
from the source, counting function-local and TYPE_CHECKING imports too; any strongly connected
component of more than one module is a circle, reported with one path around it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import grimp
import pytest

PACKAGES = ("protocol", "groundstation", "calibration", "hil")


def import_cycles(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """Strongly connected components of more than one node (or a node importing itself), each as
    one closed path a -> b -> ... -> a, sorted; Tarjan's algorithm without recursion."""
    succ = {n: sorted(set(graph.get(n, ()))) for n in graph}
    for ts in list(succ.values()):
        for t in ts:
            succ.setdefault(t, [])
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    comps: list[list[str]] = []
    for root in sorted(succ):
        if root in index:
            continue
        work = [(root, 0)]
        while work:
            node, i = work.pop()
            if i == 0:
                index[node] = low[node] = len(index)
                stack.append(node)
                on_stack.add(node)
            if i < len(succ[node]):
                work.append((node, i + 1))
                nxt = succ[node][i]
                if nxt not in index:
                    work.append((nxt, 0))
                elif nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
                continue
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    n = stack.pop()
                    on_stack.discard(n)
                    comp.append(n)
                    if n == node:
                        break
                if len(comp) > 1 or node in succ[node]:
                    comps.append(_path(sorted(comp), succ))
    return sorted(comps)


def _path(comp: list[str], succ: Mapping[str, list[str]]) -> list[str]:
    """A shortest closed path from the component's first module back to itself (breadth first)."""
    inside, start = set(comp), comp[0]
    prev: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt_frontier = []
        for n in frontier:
            for t in succ[n]:
                if t == start:
                    path = [n]
                    while path[-1] != start:
                        path.append(prev[path[-1]])
                    return [*reversed(path), start]
                if t in inside and t not in prev:
                    prev[t] = n
                    nxt_frontier.append(t)
        frontier = nxt_frontier
    raise AssertionError(f"{comp} is not strongly connected")


def production_graph() -> dict[str, set[str]]:
    g = grimp.build_graph(*PACKAGES, include_external_packages=False, exclude_type_checking_imports=False)
    return {m: g.find_modules_directly_imported_by(m) for m in g.modules}


def test_cycle_finder_finds_circles_and_only_circles() -> None:
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []
    assert import_cycles({"a": {"b"}, "b": {"a"}}) == [["a", "b", "a"]]
    assert import_cycles({"x": {"x"}}) == [["x", "x"]]
    # two circles, one of three modules reached from outside; the tail d -> e is no circle
    found = import_cycles({"p": {"a"}, "a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": {"e"}, "e": set(),
                           "m": {"n"}, "n": {"m"}})
    assert found == [["a", "b", "c", "a"], ["m", "n", "m"]]


def test_production_graph_is_read() -> None:
    graph = production_graph()
    assert "groundstation.scenario" in graph
    assert "groundstation.scenario_check" in graph["groundstation.scenario"]     # a real edge is seen


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_cycle(package: str) -> None:
    cycles = [c for c in import_cycles(production_graph()) if c[0].split(".")[0] == package]
    assert not cycles, (f"import circles in {package}: "
                        + "; ".join(" -> ".join(c) for c in cycles)
                        + ". Move the shared names into a module both import (not a function-local import).")
