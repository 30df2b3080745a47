"""bench_removal's figures: the worst write period in a window, per setting."""

from pathlib import Path
import sys

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))
from bench_removal import _figures, main, summary, worst_period_ms  # noqa: E402

MS = 1_000_000


def test_the_worst_period_is_of_writes_ending_inside_the_window():
    source = list(np.arange(0, 3000, dtype=np.int64) * MS)
    del source[1500:1512]                         # a 13 ms hole before the write at 1512
    source[100], source[101] = source[101], source[100]   # a repair arriving late
    assert worst_period_ms(source, 1000 * MS, 2000 * MS) == pytest.approx(13.0)
    assert worst_period_ms(source, 0, 1000 * MS) == pytest.approx(1.0)
    # the hole ends at 1512 ms: a window ending before it does not hold it
    assert worst_period_ms(source, 1512 * MS + 1, 2000 * MS) == pytest.approx(1.0)
    assert np.isnan(worst_period_ms(source, 5000 * MS, 6000 * MS))


def test_settings_are_compared_by_their_removal_medians():
    rows = [{'setting': s, 'removal_ms': r, 'baseline_ms': b}
            for s, r, b in [('shipped', 3.0, 2.0), ('normal', 9.0, 2.5),
                            ('shipped', 4.0, 2.2), ('normal', 6.0, 2.4),
                            ('shipped', 5.5, 2.1), ('normal', 12.0, 2.3)]]
    f = _figures(rows)
    assert f['shipped']['removal_median_ms'] == 4.0 and f['normal']['removal_median_ms'] == 9.0
    assert f['shipped']['removals_over_5ms'] == 1 and f['normal']['removals_over_5ms'] == 3
    assert f['normal']['removal_worst_ms'] == 12.0
    assert f['ratio_normal_to_shipped'] == pytest.approx(2.25)
    text = summary({'readers': 4, 'hogs': 2, 'window_s': 2.0, 'settings': f})
    assert 'normal / shipped: 2.25' in text


@pytest.mark.parametrize('args', [['--cycles', '4'], ['--readers', '0'], ['--window', '0']])
def test_bad_arguments_are_refused_in_one_line(args, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'refused' in err
