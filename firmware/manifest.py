# MicroPython manifest for a frozen Tailbot firmware image: the firmware's modules and the runtime
# part of protocol/ are compiled into the board's flash, so their bytecode, constants and qstrs
# stay out of the RAM heap (with .mpy files copied by `tailbot flash` they are loaded into it).
#
#   cd micropython/ports/esp32
#   make BOARD=ESP32_GENERIC FROZEN_MANIFEST=/path/to/tailbot/firmware/manifest.py
#
# (to keep the port's own frozen modules too, point FROZEN_MANIFEST at a two-line manifest:
#  include("$(PORT_DIR)/boards/manifest.py") and include("/path/to/tailbot/firmware/manifest.py")),
# then flash that image, set "code": "frozen" in the car's board file and run `tailbot flash`
# (which then copies only main.py, board.json and the parameters). main.py stays a file: it is
# what the board runs at boot. tests/firmware/test_fw_budget.py checks that this lists every
# module the firmware imports on every board in firmware/boards/.
# ruff: noqa: F821  (module/package are defined by MicroPython's manifest reader)

module("app.py")
module("bootcheck.py")
module("control.py")
module("executor.py")
module("failsafe.py")
module("link.py")
module("params.py")
module("version.py")
package("boards", files=("__init__.py",))
package("hal", files=("__init__.py", "sim_backend.py", "machine_backend.py", "can_backend.py"))
package("protocol", files=("__init__.py", "codec.py", "wire.py", "wire_request.py", "script.py"), base_path="..")
