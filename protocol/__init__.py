"""MAVLink dialect, MicroPython-compatible codec and motion-script encoding (shared by firmware and ground station)."""
