"""The Review tab's "Compare flights · step response" (app/review_compare.py), on a real viser
server with the real panel: flights of two recordings added, aligned, tabled; a bad alignment
said and the last overlay kept; the step response of a flight beside the tab's design."""

from __future__ import annotations

import numpy as np
import pytest
from step_flights import decimated_flight, write_mcap

from eagle_tuner.app import review_compare
from eagle_tuner.review import compare


def test_the_section_holds_as_many_flights_as_the_review_compares():
    assert review_compare.MAX_FLIGHTS == compare.MAX_FLIGHTS


def test_compare_two_recordings_and_the_step_response_of_one(panel_context, tmp_path):
    viser = pytest.importorskip("viser")
    from eagle_tuner.app.panels.review import ReviewPanel
    from eagle_tuner.app.session import TuningSession

    p, _d, a = decimated_flight(25.0, (2.0, 2.0, 0.0), seed=7)
    _p, _d, b = decimated_flight(25.0, (3.0, 1.0, 0.0), seed=8)
    write_mcap(a, tmp_path / "a.mcap", gains_id="set-a")
    write_mcap(b, tmp_path / "b.mcap", gains_id="set-b")
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    panel = None
    try:
        panel = ReviewPanel(panel_context(server, TuningSession(p)))
        sec = panel.compare
        assert not sec.add_current() and "open a recording first" in sec.state.content
        assert panel.open_bytes("a.mcap", (tmp_path / "a.mcap").read_bytes()) and panel._job.wait(60.0)
        assert panel.error is None and panel.flight == 0
        assert sec.add_current() and sec._job.wait(60.0)
        assert not sec.add_current() and "compared already" in sec.state.content
        assert panel.open_bytes("b.mcap", (tmp_path / "b.mcap").read_bytes()) and panel._job.wait(60.0)
        assert sec.add_current() and sec._job.wait(60.0)
        assert [e.label for e in sec.entries] == ["a.mcap · flight 1", "b.mcap · flight 1"]
        text = sec.table.content
        assert (
            "set-a" in text
            and "set-b" in text
            and "t = 0 at arm" in text
            and "bias roll / pitch / yaw (deg)" in text
        )
        assert sec.chart.visible and len(sec.chart.data) == 1 + 2 * review_compare.MAX_FLIGHTS
        ov = sec.overlay
        assert ov.t[0] == 0.0 and np.isfinite(sec.chart.data[1]).any() and np.isnan(sec.chart.data[5]).all()
        # an event neither flight has: said, the overlay shown stays
        sec.align.value = "roll>40"
        assert sec.refresh() and sec._job.wait(60.0)
        assert "cannot align at roll>40" in sec.state.content and sec.overlay is ov
        sec.align.value = "takeoff"
        assert sec.refresh() and sec._job.wait(60.0) and sec.overlay is not ov
        # the step response of the flight shown (b), beside this tab's design
        assert sec.start_step() and sec._job.wait(120.0)
        st = sec.step_table.content
        assert (
            "Step response of b.mcap · flight 1" in st and "| roll | 0." in st and "the design predicts" in st
        )
        assert "| yaw | cannot, because the reference moved 0.000 deg RMS" in st
        cols = sec.step_chart.data
        assert sec.step_chart.visible and len(cols) == 13 and np.isfinite(cols[1]).sum() > 40
        assert np.isnan(cols[9]).all() and np.isfinite(cols[12]).all()  # yaw refused, its design drawn
        sec.clear()
        assert sec.entries == [] and not sec.chart.visible
    finally:
        if panel is not None:
            panel.close()
        server.stop()
