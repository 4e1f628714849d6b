"""Report PNGs from a run's event log: trajectories over the arena and planned-vs-actual cost."""

from __future__ import annotations

import matplotlib.image as mpimg
import numpy as np
import pytest

from groundstation.fleet.records import RunRecorder, new_run_dir, read_events
from groundstation.report import cost_figure, tracks_from_events, write_report
from groundstation.scenario import load_scenario


def test_report_from_event_log(tmp_path):
    sc = load_scenario(None)
    folder = new_run_dir(tmp_path / "r")
    r, o = sc.robots[0], sc.objects[0]
    with RunRecorder(folder) as rec:
        for k in range(50):
            s = k / 49
            rec.event(k * 0.1, "poses", entities={r.id: [r.pose[0] + s, r.pose[1] - s, -0.7],
                                                  o.id: [o.pose[0] + 0.8 * s, o.pose[1] - 0.8 * s, 0.0]})
        rec.event(5.0, "fault", car=r.id, code=3)
    tracks = tracks_from_events(read_events(folder / "events.jsonl"))
    assert tracks[r.id].shape == (50, 3) and tracks[o.id].shape == (50, 3)
    files = write_report(folder, sc, tracks, planned={o.id: tracks[o.id][::10]},
                         costs=([1.0, 2.0, 1.5], [1.2, 2.6, 1.4], ["U1", "U2", "U1"]))
    assert [f.name for f in files] == ["report.png", "cost.png"]
    img = mpimg.imread(files[0])
    assert img.shape[0] > 300 and img.shape[1] > 300
    assert (img[..., :3] < 0.9).any(axis=-1).mean() > 0.01          # something is drawn, not a blank page
    with pytest.raises(ValueError, match="differ in length"):
        cost_figure(tmp_path / "x.png", [1.0], [1.0, 2.0])


def test_tracks_ignore_other_events():
    ev = [{"kind": "fault"}, {"kind": "poses", "entities": {"a": [0, 0, 0], "b": None}},
          {"kind": "poses", "entities": {"a": [1, 2]}}]
    t = tracks_from_events(ev)
    assert set(t) == {"a"} and np.allclose(t["a"], [[0, 0, 0], [1, 2, 0]])
