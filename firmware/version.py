# Build identity for AUTOPILOT_VERSION: build.json in the data dir, written on the ground by
# `tailbot flash` and the HIL (protocol/build.py); read on request, so it costs no heap at boot.
FILE = "build.json"


def _b8(s):
    b = str(s).encode()[:8]
    return b + bytes(8 - len(b))


def register():
    """Make AUTOPILOT_VERSION packable: its table row joins the codec's on the first request only."""
    from protocol import wire, wire_request

    for k in wire_request.MESSAGES:
        wire.MESSAGES[k] = wire_request.MESSAGES[k]


def load(store):
    """(flight_sw_version, firmware hash, dialect hash): two 8-byte ASCII values; zeros when absent."""
    doc = store.load(FILE)
    if isinstance(doc, dict):
        try:
            return int(doc.get("sw", 0)) & 0xFFFFFFFF, _b8(doc.get("firmware", "")), _b8(doc.get("dialect", ""))
        except (TypeError, ValueError):
            pass
    return 0, bytes(8), bytes(8)
