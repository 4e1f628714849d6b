"""One source per fact: the ground station's dialect numbers come from the generated protocol/messages.py."""

from __future__ import annotations

import ast
from pathlib import Path

from protocol import messages as M

ROOT = Path(__file__).resolve().parents[2]
# modules of the ground station that name dialect numbers
SOURCES = ["groundstation/fleet/wire.py", "groundstation/fleet/scripts.py", "groundstation/fleet/session.py",
           "groundstation/fleet/words.py", "groundstation/executive.py"]


def _hand_copies(path: Path) -> list[str]:
    """Module-level `NAME = <int literal>` (or a tuple of them / range()) where NAME is in the dialect."""
    tree = ast.parse(path.read_text())
    dialect = {k for k, v in vars(M).items() if isinstance(v, int) and k.isupper()}
    out = []
    for node in tree.body:
        if not isinstance(node, ast.Assign):
            continue
        names = [t.id for t in node.targets if isinstance(t, ast.Name)]
        for t in node.targets:
            if isinstance(t, ast.Tuple):
                names += [e.id for e in t.elts if isinstance(e, ast.Name)]
        literal = isinstance(node.value, ast.Constant) and isinstance(node.value.value, int)
        literal |= isinstance(node.value, ast.Call) and getattr(node.value.func, "id", "") == "range"
        literal |= isinstance(node.value, ast.Tuple) and all(isinstance(e, ast.Constant) for e in node.value.elts)
        aliases = {"SCRIPT_" + n.removeprefix("TAILBOT_SCRIPT_") for n in dialect if n.startswith("TAILBOT_SCRIPT_")}
        aliases |= {"END_" + n.removeprefix("TAILBOT_END_") for n in dialect if n.startswith("TAILBOT_END_")}
        aliases |= {"ROLE_" + n.removeprefix("TAILBOT_ROLE_") for n in dialect if n.startswith("TAILBOT_ROLE_")}
        if literal:
            out += [f"{path.name}:{node.lineno} {n}" for n in names if n in dialect or n in aliases]
    return out


def test_no_hand_copied_dialect_numbers() -> None:
    found = [h for s in SOURCES for h in _hand_copies(ROOT / s)]
    assert not found, f"import these from protocol.messages instead: {found}"


def test_the_detector_sees_a_hand_copy(tmp_path: Path) -> None:
    f = tmp_path / "x.py"
    f.write_text("MAV_TYPE_GCS = 6\nSCRIPT_IDLE, SCRIPT_DONE = range(2)\nOTHER = 3\n")
    assert _hand_copies(f) == ["x.py:1 MAV_TYPE_GCS", "x.py:2 SCRIPT_IDLE", "x.py:2 SCRIPT_DONE"]


def test_wire_values_are_the_dialect_values() -> None:
    from groundstation.fleet import scripts as C
    from groundstation.fleet import wire as W

    assert W.SCRIPT_STATES[W.SCRIPT_ABORTED] == "aborted" and W.SCRIPT_RUNNING == M.TAILBOT_SCRIPT_RUNNING
    assert (W.ENTITY_OWN, W.ENTITY_TARGET, W.ENTITY_PARTNER) == (0, 1, 2)
    assert C.END_TIME == M.TAILBOT_END_TIME and C.ROLE_LEADER == M.TAILBOT_ROLE_LEADER
