"""Hardware-in-the-loop harness: physics world, virtual camera, simulated radio, firmware runner."""
