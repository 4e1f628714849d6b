"""The live view: a web page that watches (and stops) a run, or replays a run folder.

`scene` turns a scenario into the static picture (arena, obstacles, goals, markers); `state` builds
the per-cycle snapshot the loop offers; `publisher` is the bounded, drop-oldest hand-over between the
control loop and the web server, so the loop never waits for a browser; `server` is the aiohttp
HTTP + WebSocket server in its own thread; `replay` reads a run folder back into the same page;
`live` wires it all to a `Runtime`; `video` and `mcap_export` write a run for sharing.
"""

from groundstation.view.options import ViewOptions, add_view_arguments, view_options

__all__ = ["ViewOptions", "add_view_arguments", "view_options"]
