"""Stamp differences: latency and period statistics."""

import numpy as np
import pytest

from swg_actuator.analysis.latency import latency_stats, period_stats


def test_latency_and_period_stats():
    sent = np.arange(0, 1000) * 1_000_000                     # 1 kHz, ns
    lat = np.concatenate([np.full(990, 200_000), np.full(10, 5_000_000)])  # 0.2 ms, 5 ms
    s = latency_stats(sent, sent + lat)
    assert s.n == 1000
    assert s.p50_ms == pytest.approx(0.2)
    assert s.max_ms == pytest.approx(5.0)
    assert s.mean_ms == pytest.approx(0.99 * 0.2 + 0.01 * 5.0)
    p = period_stats(sent)
    assert p.mean_ms == pytest.approx(1.0) and p.std_ms == pytest.approx(0.0)
    assert latency_stats([], []).n == 0
