"""The cost limits of the detector's settings: every door (Python, TOML, API) is this one."""

from __future__ import annotations

import pytest

from detector import DetectorConfig
from detector.config import MAX_HAMPEL_WINDOW, MAX_WINDOW, MAX_WINDOW_WORK


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"window": MAX_WINDOW + 1, "hampel_window": 3}, "window"),
        ({"window": 40, "hampel_window": MAX_HAMPEL_WINDOW + 2}, "hampel_window"),
        ({"window": MAX_WINDOW_WORK // 9 + 1, "hampel_window": 9}, "window × hampel_window"),
        ({"window": 10**400}, "window"),
        ({"n_sigmas": 10**400}, "n_sigmas"),
    ],
)
def test_costly_settings_are_refused_naming_the_field(changes, field):
    with pytest.raises(ValueError) as e:
        DetectorConfig(**changes)
    assert str(e.value).startswith(field)
    assert len(str(e.value)) < 200  # never echoes a huge input


def test_the_corners_of_the_limits_are_allowed():
    DetectorConfig(window=MAX_WINDOW, hampel_window=3)
    DetectorConfig(window=MAX_WINDOW_WORK // MAX_HAMPEL_WINDOW, hampel_window=MAX_HAMPEL_WINDOW)
    DetectorConfig(window=MAX_WINDOW_WORK // 9, hampel_window=9)


@pytest.mark.parametrize("window", [2, 3, 5, MAX_WINDOW_WORK // 9 + 1, MAX_WINDOW + 1])
def test_a_refused_window_names_the_windows_usable_with_the_hampel_window(window):
    hi = MAX_WINDOW_WORK // 9
    with pytest.raises(ValueError, match=f"with hampel_window 9, window can be 9 to {hi}"):
        DetectorConfig(window=window, hampel_window=9)
    DetectorConfig(window=9, hampel_window=9)  # both ends named are allowed
    DetectorConfig(window=hi, hampel_window=9)
