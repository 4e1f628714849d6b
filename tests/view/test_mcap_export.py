"""`tailbot view RUN_DIR --export FILE.mcap`, read back with the `mcap` library: every channel's
schema is a Foxglove schema, and the poses in it equal the run's records."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.fleet.records import read_events

ROOT = Path(__file__).resolve().parents[2]
FOXGLOVE = {"foxglove.SceneUpdate", "foxglove.PoseInFrame", "foxglove.Log"}


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_mcap_export_has_foxglove_schemas_and_the_recorded_poses(tmp_path, killed_run):
    pytest.importorskip("foxglove")
    reader_mod = pytest.importorskip("mcap.reader")
    decoder = pytest.importorskip("mcap_protobuf.decoder")
    out = tmp_path / "run.mcap"
    r = subprocess.run([sys.executable, "-m", "groundstation.cli", "view", str(killed_run), "--export", str(out)],
                       cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True,
                       timeout=240)
    assert r.returncode == 0, r.stderr
    records = [e for e in read_events(killed_run / "events.jsonl") if e["kind"] == "poses"]
    with out.open("rb") as f:
        reader = reader_mod.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        summary = reader.get_summary()
        topics = {}
        for c in summary.channels.values():
            sch = summary.schemas[c.schema_id]
            topics[c.topic] = sch.name
            assert sch.name in FOXGLOVE and sch.encoding == "protobuf" and c.message_encoding == "protobuf"
        assert {"/scene/arena", "/scene/entities", "/plan", "/log", "/mavlink", "/poses/r1", "/poses/o1"} <= set(topics)
        got: dict[str, list] = {"r1": [], "o1": []}
        n_mav = 0
        for _, channel, _, msg in reader.iter_decoded_messages():
            if channel.topic.startswith("/poses/"):
                q = msg.pose.orientation
                got[channel.topic.split("/")[-1]].append(
                    (msg.pose.position.x, msg.pose.position.y, 2 * math.atan2(q.z, q.w)))
            elif channel.topic == "/mavlink":
                n_mav += 1
    for eid, poses in got.items():
        want = [r["entities"][eid] for r in records if eid in r["entities"]]
        assert len(poses) == len(want) > 60
        for (x, y, th), (wx, wy, wth) in zip(poses, want, strict=True):
            assert x == pytest.approx(wx, abs=1e-9) and y == pytest.approx(wy, abs=1e-9)
            assert math.remainder(th - wth, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)
    assert n_mav > 100                      # the raw MAVLink frames of run.tlog
