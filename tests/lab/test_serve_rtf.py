"""`tailbot sim serve` says whether it keeps real time: its achieved real-time factor per window."""

from __future__ import annotations

from hil.serve import RealTimeMeter, status_line


def test_meter_reports_the_factor_per_window_and_warns_below_0_9():
    wall = [100.0]
    m = RealTimeMeter(10.0, wall=lambda: wall[0])
    assert m.sample(0.0) is None                       # the first sample anchors the window
    wall[0] = 105.0
    assert m.sample(5.0) is None                       # the window is not over yet
    wall[0] = 110.0
    st = m.sample(9.9)
    assert st == {"sim_s": 9.9, "rtf": 0.99, "window_s": 10.0, "slow": False}
    assert "real-time factor 0.99x" in status_line(st) and "WARNING" not in status_line(st)
    wall[0] = 120.0
    slow = m.sample(16.9)                              # 7 simulated s in 10 wall s
    assert slow is not None and slow["rtf"] == 0.7 and slow["slow"]
    assert "WARNING: real-time factor 0.70x < 0.9x" in status_line(slow)
    assert m.total(16.9) == 0.845
