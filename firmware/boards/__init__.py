# Board files: JSON documents naming the HAL backend and its pins/settings.
#   --board sim            -> boards/sim.json next to this file
#   --board path/x.json    -> that file
#   no flag (on a board)   -> /board.json written by `tailbot flash`, else boards/sim.json
import json


def _read(path):
    with open(path) as f:
        return json.load(f)


def load(name, here="."):
    if name is None:
        for cand in ("/board.json", here + "/board.json"):
            try:
                return _read(cand)
            except OSError:
                pass
        name = "sim"
    if name.endswith(".json"):
        return _read(name)
    for cand in (here + "/boards/" + name + ".json", "boards/" + name + ".json"):
        try:
            return _read(cand)
        except OSError:
            pass
    raise ValueError("unknown board %r: no boards/%s.json (try sim, esp32_pwm, esp32_can)" % (name, name))
