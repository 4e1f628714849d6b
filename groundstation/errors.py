"""Errors the CLI turns into exit code 2 with a one-line reason."""


class BadInput(ValueError):
    """User-supplied input (file, flag, formula, frame) is wrong; the message names the problem and the fix."""


class LinkError(RuntimeError):
    """A MAVLink link could not be opened or was lost."""


class CameraError(RuntimeError):
    """A camera source is missing or stopped delivering frames."""
