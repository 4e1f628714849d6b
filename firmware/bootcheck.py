# Boot check, run by `tailbot flash` over mpremote after copying: `import bootcheck; bootcheck.run()`.
# Imports what main.py imports, in its order (main.BOOT_IMPORTS, a collection after each, so the heap
# figures are the real boot's), the board's backend, and builds the App on the base HAL over a
# scratch store (no hardware touched, the car's journal and parameters untouched), then prints the
# heap figures. A firmware that does not fit (MemoryError) or does not import shows as a traceback.
import gc
import sys


def _quiet(text):
    pass


def _has_machine():
    try:
        import machine  # noqa: F401
    except ImportError:
        return False
    return True


def run(board=None):
    from main import load_modules

    load_modules()
    import boards
    import hal

    cfg = boards.load(board, ".")
    backend = cfg.get("backend", "sim")
    mod = hal.BACKENDS.get(backend)
    if mod is None:
        raise ValueError("board.json: unknown HAL backend %r (choose one of %s)" % (
            backend, ", ".join(sorted(hal.BACKENDS))))
    if backend == "sim" or _has_machine():   # machine/can backends need a board's `machine` module
        __import__(mod, None, None, ["make"])
    from app import App

    scratch = cfg.get("data", "/data").rstrip("/") + "/bootcheck"
    store = hal.Store(scratch)
    h = hal.Hal(store)
    h.log = _quiet
    App(h, None)
    for name in ("exec.json", "exec.json.tmp", "params.json"):
        store.remove(name)
    try:
        import os

        os.rmdir(scratch)
    except OSError:
        pass
    gc.collect()
    sys.stdout.write("TAILBOT BOOTCHECK OK alloc=%d free=%d\n" % (gc.mem_alloc(), gc.mem_free()))
