"""Dialect numbers in words, read from the dialect XML itself (one source: protocol/tailbot.xml).

Why: the operator must read "segment timed out before its end condition", not "fault code 1";
the descriptions already live in the dialect, so nothing is copied by hand.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

import protocol

XML = Path(protocol.__file__).resolve().parent / "tailbot.xml"


@functools.lru_cache(maxsize=None)
def enum_entries(enum: str) -> dict[int, tuple[str, str]]:
    """value -> (name, description) of one enum of tailbot.xml (empty when the enum is absent)."""
    root = ET.parse(XML).getroot()
    out: dict[int, tuple[str, str]] = {}
    for e in root.iter("enum"):
        if e.get("name") != enum:
            continue
        for entry in e.iter("entry"):
            desc = (entry.findtext("description") or "").strip().rstrip(".")
            out[int(entry.get("value", "0"), 0)] = (entry.get("name", ""), desc)
    return out


def fault_words(code: int, detail: int | None = None) -> str:
    """e.g. 'fault code 1 TIMEOUT: segment timed out before its end condition (detail 2)'."""
    name, desc = enum_entries("TAILBOT_FAULT_CODE").get(code, ("UNKNOWN", "not a fault code of this dialect"))
    short = name.removeprefix("TAILBOT_FAULT_")
    extra = f" (detail {detail})" if detail not in (None, 0) else ""
    text = desc[:1].lower() + desc[1:] if desc else ""
    return f"fault code {code} {short}: {text}{extra}"
