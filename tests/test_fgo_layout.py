"""fgo.StateLayout: one clock bias per named constellation, never a silent rewrite of `systems`."""
from __future__ import annotations

import pytest

from course_lib import fgo, gnss


def test_default_systems_follow_the_number_of_clocks():
    assert fgo.StateLayout().systems == (gnss.GPS,)
    assert fgo.StateLayout(n_sys=2).system_names == ("GPS", "BDS")
    assert fgo.StateLayout(n_sys=0).systems == ()


def test_explicit_systems_are_kept():
    assert fgo.StateLayout(n_sys=1, systems=(gnss.BDS,)).system_names == ("BDS",)


def test_systems_that_do_not_match_the_clocks_are_refused():
    """It used to replace (BDS,) by (0, 1) for n_sys=2 without a word."""
    with pytest.raises(ValueError, match=r"one constellation per clock bias \(n_sys = 2\), got 1"):
        fgo.StateLayout(n_sys=2, systems=(gnss.BDS,))
