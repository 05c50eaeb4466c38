import pytest

from dart_trainer.stats import wilson_interval


def test_wilson_interval_matches_known_values():
    # 16/20 (a paper-sized evaluation): the standard Wilson 95% interval.
    low, high = wilson_interval(16, 20)
    assert low == pytest.approx(0.5840, abs=1e-4) and high == pytest.approx(0.9193, abs=1e-4)
    assert wilson_interval(0, 20)[0] == 0.0 and wilson_interval(0, 20)[1] == pytest.approx(
        0.1611, abs=1e-4
    )
    assert wilson_interval(20, 20)[1] == 1.0


def test_wilson_interval_refuses_impossible_counts():
    with pytest.raises(ValueError, match="0 <= successes <= trials"):
        wilson_interval(21, 20)
    with pytest.raises(ValueError, match="trials > 0"):
        wilson_interval(0, 0)
