"""Mission-upload heap headroom of the real .mpy firmware under MicroPython at the board heap.

Why: in session 7, 244-432 B more sim-HAL bytecode made every upload fail at the 128k board heap
("stuck at item 0"): the heap had ~30 kB free but no free block over ~1.4 kB, and the lazy
`from protocol import script` of the first item needed more (MemoryError, reported only as a
`link:` STATUSTEXT). Now protocol.script loads at boot (firmware/main.py BOOT_IMPORTS) and an upload
is kept in a 32 B-a-segment buffer; these tests fail when the headroom shrinks again. Figures
(session 8, unix port 64-bit): the largest upload (64 segments) needs 116-117k, the firmware boots
from 112k; at 128k ~16.5 kB are free after it. See firmware/README.md "Memory budget".
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.firmware_runner import FirmwareProcess, board_heap, parse_heap
from protocol import codec
from protocol import script as S

TICK_US = 10000
HEADROOM = 10 * 1024       # the largest upload must still load with this much less heap than the board's
FREE_AFTER = 12 * 1024     # free heap (after a collection) left at the board heap after the largest upload


def _segments(n: int) -> list[S.Segment]:
    out = []
    for i in range(n):
        if i % 3 == 2:
            out.append(S.Segment(S.ARC, 0.3, 0, 5.0, 1.0, 0.5, 0.5))
        else:
            out.append(S.Segment(S.LINE, 0.3, 0, 5.0, 0.0, 0.1 * i, -0.2 * i))
    return out


def upload_at(tmp: Path, heap: str, n_segments: int) -> tuple[list[int], list[str], dict | None]:
    """Boot the firmware at `heap`, feed it GCS heartbeats and pose fixes, upload an n-segment script
    the way the ground station does (an item per MISSION_REQUEST_INT); (MISSION_ACK results,
    STATUSTEXTs, the firmware's heap report at shutdown)."""
    gcs = codec.Packer(255, 190)
    tracker = codec.Packer(254, 200)
    items = S.to_mission_items(S.Script(7, _segments(n_segments), target=3), 1, 1)
    parser = codec.Parser(None)
    acks: list[int] = []
    texts: list[str] = []
    fw = FirmwareProcess(1, tmp / "car", heap=heap)
    fw.start()
    try:
        pending = b""
        for k in range(400 + 3 * len(items)):
            rx = pending
            pending = b""
            if k % 50 == 0:
                rx += gcs.pack("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4,
                               mavlink_version=3)
            if k % 5 == 0:
                for entity, x in ((0, 0.1), (1, 0.5)):
                    rx += tracker.pack("TAILBOT_POSE", time_usec=k * TICK_US, x=x, y=0.2, theta=0.3, entity=entity,
                                       flags=1)
            if k == 100:
                rx += gcs.pack("MISSION_COUNT", count=len(items), target_system=1, target_component=1, mission_type=0)
            _, tx = fw.tick(k * TICK_US, {}, rx)
            parser.feed(tx)
            while (m := parser.get()) is not None:
                if m.name == "MISSION_REQUEST_INT":
                    pending += gcs.pack("MISSION_ITEM_INT", **items[m.fields["seq"]])
                elif m.name == "MISSION_ACK":
                    acks.append(m.fields["type"])
                elif m.name == "STATUSTEXT":
                    texts.append(m.fields["text"].decode())
            if acks and k > 150:
                break
    finally:
        fw.close()
    return acks, texts, fw.heap_report


@pytest.mark.micropython
def test_the_largest_upload_loads_at_the_board_heap_with_free_heap_left(micropython: str, tmp_path: Path) -> None:
    n = 64     # firmware/link.py MAX_ITEMS: a header and 64 segments
    acks, texts, rep = upload_at(tmp_path, board_heap("sim"), n)
    assert acks == [0], (acks, texts)
    assert "script 7 loaded (%d segments)" % n in texts, texts
    assert rep is not None and rep["free"] >= FREE_AFTER, (
        f"{rep}: under {FREE_AFTER // 1024} kB free at the {board_heap('sim')} board heap after a {n}-segment upload")


@pytest.mark.micropython
def test_the_largest_upload_has_heap_headroom(micropython: str, tmp_path: Path) -> None:
    """The same upload at the board heap less HEADROOM: an upload needs contiguous blocks, which the
    free-heap figure alone does not show, so the headroom is measured as heap the firmware can lose."""
    heap = "%d" % (parse_heap(board_heap("sim")) - HEADROOM)
    acks, texts, _ = upload_at(tmp_path, heap, 64)
    assert acks == [0], f"a 64-segment upload failed at {int(heap) // 1024}k (board heap less " \
                        f"{HEADROOM // 1024}k): acks {acks}, texts {texts}"
