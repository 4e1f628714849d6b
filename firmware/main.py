# Tailbot firmware entry point.
#   micropython firmware/main.py --board sim --data DIR [--sysid N]     (HIL / tests)
#   on a board: main.py runs at boot, reads /board.json and keeps data in /data
#   `import bootcheck; bootcheck.run()` is tailbot flash's boot check (firmware/bootcheck.py).
import sys


def _here():
    f = globals().get("__file__", "")
    cut = f.rfind("/")
    if cut < 0:
        return "."
    return f[:cut] or "/"


def _setup_path():
    here = _here()
    if here not in sys.path:
        sys.path.insert(0, here)
    # protocol/ sits beside firmware/ in the repo, and beside main.py on the board.
    h = here.rstrip("/")
    cut = h.rfind("/")
    if here == ".":
        parent = ".."
    elif cut < 0:
        parent = "."
    elif cut == 0:
        parent = "/"
    else:
        parent = h[:cut]
    for p in (parent, here):
        if p not in sys.path:
            sys.path.append(p)


def parse_args(argv):
    opts = {"board": None, "data": None, "sysid": None}
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in ("--board", "--data", "--sysid") and i + 1 < len(argv):
            opts[a[2:]] = argv[i + 1]
            i += 2
            continue
        if a in ("-h", "--help"):
            sys.stderr.write("usage: main.py [--board NAME|FILE.json] [--data DIR] [--sysid N]\n")
            raise SystemExit(0)
        sys.stderr.write("main.py: unknown argument %r (use --board, --data, --sysid)\n" % a)
        raise SystemExit(2)
    if opts["sysid"] is not None:
        try:
            opts["sysid"] = int(opts["sysid"])
        except ValueError:
            sys.stderr.write("main.py: --sysid must be an integer 1..250\n")
            raise SystemExit(2) from None
    return opts


# Imported one at a time with a collection after each, before anything else is allocated: each
# module's load garbage is then reused by the next module instead of being left as holes all over
# the heap, so the firmware sits packed at the bottom and the rest of the heap stays one free block.
# protocol.script (every mission upload needs it) is among them: loaded mid-run it needs contiguous
# blocks a fragmented heap no longer has (session 8: "stuck at item 0" at the 128k board heap).
# The order is measured (tests/firmware/test_fw_heap.py): protocol.codec/wire loaded ahead of boards
# and hal left 7 kB more live heap on the unix port.
BOOT_IMPORTS = ("boards", "hal", "control", "executor", "params", "failsafe", "protocol.script", "link", "app")


def load_modules():
    """The firmware's modules in BOOT_IMPORTS order, a collection after each; main(), bootcheck and
    bench/firmware.py boot through this, so their heap figures are the same boot's."""
    import gc

    gc.collect()
    for name in BOOT_IMPORTS:
        __import__(name)
        gc.collect()


def main(argv=None):
    _setup_path()
    load_modules()
    import boards
    import hal
    from app import App

    if argv is None:
        argv = sys.argv[1:]
    opts = parse_args(argv)
    try:
        cfg = boards.load(opts["board"], _here())
        data = opts["data"] or cfg.get("data", "/data")
        h = hal.make(cfg, data)
        app = App(h, opts["sysid"])
    except (ValueError, OSError) as exc:
        sys.stderr.write("main.py: error: %s\n" % exc)
        raise SystemExit(2) from None
    app.run()


if __name__ == "__main__":
    main()
