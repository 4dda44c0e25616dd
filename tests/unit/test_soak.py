"""What scripts/soak.py reads from a session: the real-time factor of every minute, the RSS
slope after the first minute, the CPU per sample per minute (synthetic samples)."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def soak(script_module):
    return script_module("soak")


def _diag(rtf_of_minute, t0=1000.0):
    """The plant's /diagnostics every second: at RTF r in minute m."""
    rows, sim = [], 0.0
    for s in range(60 * len(rtf_of_minute) + 1):
        rows.append({"t": t0 + s, "wall_time_s": float(s), "sim_time_s": sim})
        sim += rtf_of_minute[min(s // 60, len(rtf_of_minute) - 1)]
    return rows


def test_the_real_time_factor_of_every_whole_minute(soak):
    got = soak._per_minute_rtf(_diag([1.0, 0.95, 1.0]))
    assert got == pytest.approx([1.0, 0.95, 1.0])


def test_rss_slope_after_the_first_minute_and_growth_from_minute_2(soak):
    # 100 MB, +10 MB in the first minute (start-up), then +1 MB a minute
    rows = [{"t": 1000.0 + t, "procs": {"site": ((100 + (10 * t / 60 if t <= 60 else
                                                         10 + (t - 60) / 60)) * 1e6, 0.0)}}
            for t in range(0, 301, 30)]
    m = soak._memory(rows, 1000.0)["site"]
    assert m["slope_after_minute_1_mb_per_min"] == pytest.approx(1.0)
    assert m["growth_from_minute_2_mb"] == pytest.approx(3.0)


def test_cpu_per_sample_per_minute_drifts_as_the_samples_say(soak):
    """2 ms samples at RTF 1 (30 000 a minute); 30 ms of CPU per second in minute 0, 60 ms
    in minute 1: 60 and 120 us per sample."""
    diag = _diag([1.0, 1.0])
    cpu, rows = 0.0, []
    for t in range(0, 121, 30):
        rows.append({"t": 1000.0 + t, "procs": {"site": (0, cpu)}})
        cpu += 30 * (0.03 if t < 60 else 0.06)
    got = soak._cpu_per_sample(rows, 1000.0, diag, 0.002)
    assert got["site"] == pytest.approx([60.0, 120.0])
