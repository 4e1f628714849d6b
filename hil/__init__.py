"""Hardware-in-the-loop harness: physics world, virtual camera, simulated radio, firmware runner."""

# The [hil.*] table checks of `tailbot scenarios` / load_scenario (the core cannot import us).
from hil import scenario_checks as _scenario_checks  # noqa: E402,F401
