"""Wordings issue 30 lists: the clamp_id report says why the dissertation's interval times and trajectory time differ."""

from plir_twin.apps.reproduce import CASES, _as_printed


def test_the_clamp_id_report_says_the_dissertations_times_do_not_add_up():
    note = _as_printed(CASES["clamp_id"]["dissertation"], "6.1.2")
    assert "0.6 + 0.7 + 0.4 s sum to 1.7 s" in note and "gives the trajectory 1.8 s" in note


def test_no_note_where_the_times_add_up():
    assert _as_printed(CASES["clamp_full"]["dissertation"], "6.1.1") == ""  # 0.7 + 0.6 + 0.5 = 1.8 s
    assert _as_printed(CASES["jumper"]["dissertation"], "6.2") == ""  # nothing reported
