"""Record and Analysis tabs driven through their GUI handles, on a real zenoh bus with a real simulated
vehicle, a real Replayer on its own peer, the real paper pipeline, and one real Chromium screenshot."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.ground.ui.dashboard import Dashboard, UiConfig
from groundstation.ground.ui.panels.analysis import AnalysisPanel
from groundstation.ground.ui.panels.recording import RecordPanel
from groundstation.infra import protocol
from groundstation.infra.bus import BusConfig, open_session, wait_for
from groundstation.offline.recording import Replayer, read_messages, recording_span
from groundstation.vehicle.sim_node import SimNode
from tests.support.ports import free_port

REPLAY_VID = "replay1"


@pytest.fixture(scope="module")
def rig():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = open_session(BusConfig(listen=(endpoint,)))
    remote = open_session(BusConfig(connect=(endpoint,)))  # the replayer runs elsewhere on the network
    node = dash = None
    try:
        node = SimNode(bus, "boxfish1", seed=1).start()
        dash = Dashboard(bus, "gs-rectest", UiConfig(port=free_port())).start()
        assert wait_for(lambda: dash.selection.vid == "boxfish1"
                        and dash.fleet.get("boxfish1").latest is not None, 30.0)
        yield dash, remote
    finally:
        if dash is not None:
            dash.extra["Record"].close()
            dash.stop()
        if node is not None:
            node.stop()
        remote.close()
        bus.close()


@pytest.fixture(scope="module")
def recording(rig, tmp_path_factory):
    """Press Record, let the simulator publish >= 100 States, press Stop: the file the panel wrote."""
    dash, _ = rig
    panel: RecordPanel = dash.extra["Record"]
    folder = tmp_path_factory.mktemp("rec")
    panel.folder.value = str(folder)
    panel.record.value = True  # the Record button
    assert wait_for(lambda: panel.recording, 5.0), panel.last_error
    assert panel.stop.visible and not panel.record.visible
    key = protocol.state_key("boxfish1")
    assert wait_for(lambda: (r := panel.recorder) is not None and r.stats.by_topic.get(key, 0) >= 100, 15.0)
    assert wait_for(lambda: "REC" in panel.rec_info.content, 3.0)
    panel.stop.value = True  # the Stop button
    assert wait_for(lambda: not panel.recording, 10.0)
    assert panel.record.visible
    path = panel.last_path
    assert path is not None and path.parent == folder and path.suffix == ".mcap"
    return path


def test_record_writes_the_bus_to_mcap(rig, recording):
    dash, _ = rig
    panel: RecordPanel = dash.extra["Record"]
    states = [m.message() for m in read_messages(recording) if m.topic == protocol.state_key("boxfish1")]
    assert len(states) >= 100
    assert all(isinstance(s, protocol.State) and s.vid == "boxfish1" and s.source == "sim" for s in states)
    seqs = [s.seq for s in states]
    assert seqs == sorted(seqs)
    t0, t1, counts = recording_span(recording)  # the MCAP summary was written: the file was finished
    assert t1 > t0 and counts[protocol.state_key("boxfish1")] == len(states)
    # The panel shows the saved file, its message count, drops and size.
    assert wait_for(lambda: "saved" in panel.rec_info.content, 3.0)
    html = panel.rec_info.content
    assert recording.name in html and str(recording.parent) in html
    assert f"{sum(counts.values()):,} messages" in html and "0 dropped" in html
    assert "KiB" in html or " B" in html


def test_record_into_an_unwritable_folder_reports_the_error(rig, tmp_path):
    dash, _ = rig
    panel: RecordPanel = dash.extra["Record"]
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    panel.folder.value = str(blocker / "sub")
    panel.record.value = True
    assert wait_for(lambda: "could not record" in panel.rec_info.content, 5.0)
    assert not panel.recording and panel.record.visible and not panel.record.disabled


def test_replay_controls_drive_the_replayer(rig, recording):
    dash, remote = rig
    panel: RecordPanel = dash.extra["Record"]
    live = panel.replay_banner.content
    assert "REPLAY" not in live and "live" in live  # boxfish1 is the simulator
    assert panel.play.disabled and panel.position.disabled
    rep = Replayer(remote, recording, vehicle_id=REPLAY_VID, exit_at_end=False, speed=0.5).start()
    try:
        assert wait_for(lambda: (t := dash.fleet.get(REPLAY_VID)) is not None and t.latest is not None
                        and t.latest.source == "replay", 15.0)
        dash.link_panel.picker.value = REPLAY_VID
        assert dash.selection.vid == REPLAY_VID
        assert wait_for(lambda: "REPLAY" in panel.replay_banner.content and not panel.pause.disabled, 5.0)
        assert recording.name in panel.replay_banner.content
        assert panel.position.max == pytest.approx(round(rep.duration_s, 1), abs=0.11)
        # Pause from the GUI: the replayer stops and its status says so, back in the panel.
        panel.pause.value = True
        assert wait_for(lambda: not rep.status().playing, 3.0)
        assert wait_for(lambda: (st := panel.replay_status(REPLAY_VID)) is not None and not st.playing, 3.0)
        assert wait_for(lambda: panel.play.visible and not panel.pause.visible, 3.0)
        # Seek with the time slider while paused: the replayer's position moves there.
        target = round(rep.duration_s / 2, 1)
        panel.position.value = target
        assert wait_for(lambda: rep.status().position_s == pytest.approx(target, abs=0.01), 3.0)
        assert wait_for(lambda: (st := panel.replay_status(REPLAY_VID)) is not None
                        and st.position_s == pytest.approx(target, abs=0.01), 3.0)
        # Speed slider, then play: it plays on from the seek point at the new speed.
        panel.speed.value = 2.0
        assert wait_for(lambda: rep.status().speed == 2.0, 3.0)
        sent = rep.sent
        panel.play.value = True
        assert wait_for(lambda: rep.status().playing and rep.sent > sent + 10, 5.0)
        assert rep.status().position_s > target
        # Every command went to the replayed vehicle's key only.
        assert {vid for vid, _ in panel.sent_commands} == {REPLAY_VID}
        assert [c.action for _, c in panel.sent_commands][-4:] == ["pause", "seek", "speed", "play"]
    finally:
        rep.close()
        dash.link_panel.picker.value = "boxfish1"


def test_a_paused_replay_shows_replay_paused_and_live_link_loss_still_shows(rig, recording):
    """A paused replay sends no State: the status says REPLAY PAUSED (the replayer's status says so), not
    LINK LOST; a replayer that is gone, and a live vehicle that stops, still show LINK LOST."""
    dash, remote = rig
    vid = "replay2"
    status = dash.link_panel
    rep = Replayer(remote, recording, vehicle_id=vid, exit_at_end=False, speed=0.5).start()
    node = None
    try:
        assert wait_for(lambda: (t := dash.fleet.get(vid)) is not None and t.latest is not None, 15.0)
        dash.link_panel.picker.value = vid
        assert wait_for(lambda: 'data-link="ok"' in status.status.content, 5.0), status.status.content
        panel: RecordPanel = dash.extra["Record"]
        assert wait_for(lambda: not panel.pause.disabled, 5.0)
        panel.pause.value = True
        assert wait_for(lambda: not rep.status().playing, 3.0)
        time.sleep(2.5)  # longer than the link-loss time: no State since the pause
        assert dash.fleet.get(vid).snapshot().lost  # the telemetry alone would say LINK LOST ...
        card = status.status.content
        assert 'data-link="replay_paused"' in card and "REPLAY PAUSED" in card and "LINK LOST" not in card
        assert "REPLAY PAUSED" in status.banner.content and "LINK LOST" not in status.banner.content
        # The replayer goes away: its status stops, and the link shows lost (status stale after 1.5 s).
        rep.close()
        t_gone = time.monotonic()
        assert wait_for(lambda: 'data-link="lost"' in status.status.content, 5.0), status.status.content
        assert "LINK LOST" in status.banner.content
        assert time.monotonic() - t_gone <= 1.5 + 1.5
        # A live vehicle that stops still shows LINK LOST within 1.5 s.
        node = SimNode(remote, "livefish", seed=3).start()
        assert wait_for(lambda: (t := dash.fleet.get("livefish")) is not None and t.latest is not None, 15.0)
        dash.link_panel.picker.value = "livefish"
        assert wait_for(lambda: 'data-link="ok"' in status.status.content, 5.0), status.status.content
        t_stop = time.monotonic()
        node.stop()
        node = None
        assert wait_for(lambda: "LINK LOST" in status.banner.content, 3.0)
        elapsed = time.monotonic() - t_stop
        assert elapsed <= 1.5, f"LINK LOST after {elapsed:.2f} s"
        assert 'data-link="lost"' in status.status.content or "LINK LOST" in status.banner.content
    finally:
        rep.close()
        if node is not None:
            node.stop()
        dash.link_panel.picker.value = "boxfish1"


def test_analysis_runs_the_paper_report_and_shows_table_and_figures(rig, tmp_path, artifacts):
    dash, _ = rig
    panel: AnalysisPanel = dash.extra["Analysis"]
    assert not panel.results.visible
    panel.out.value = str(tmp_path / "paper")
    assert panel.quick.value is True
    panel.seeds.value = 2  # the report itself is tested in test_paper.py; here the panel around it
    panel.run.value = True  # the Run button
    assert wait_for(lambda: panel.running and panel.bar.visible, 5.0)
    assert panel.run.disabled
    assert not panel.start()  # a second run is refused while one runs
    assert panel.done.wait(240.0), "paper report did not finish"
    assert panel.error == "", panel.error
    fracs = [f for f, _ in panel.progress_log]
    assert len(fracs) >= 5 and fracs == sorted(fracs) and fracs[-1] == pytest.approx(1.0)
    result = panel.result
    assert result is not None and result["monte_carlo"]["seeds"] == 2
    pngs = [f["path"] for f in result["figures"].values() if Path(f.get("path", "")).exists()]
    assert len(pngs) >= 8 and panel.shown_images == len(pngs)
    assert panel.results.visible and not panel.bar.visible and not panel.run.disabled
    table = panel._results[0].content
    for row in result["table"]:
        assert row[0].split(" (")[0].replace("'", "&#x27;") in table
    assert "done in" in panel.status.content
    img = panel._results[1].image
    assert img.dtype == np.uint8 and img.shape[1] <= 720 and img.std() > 5  # a real picture, not blank
    (artifacts / "analysis_table.html").write_text(table)


def _click(page, locator) -> None:
    """A plain mouse click at the element: Playwright's actionability wait takes ~15 s here while
    software WebGL keeps the page busy."""
    box = locator.bounding_box()
    assert box is not None
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)


@pytest.mark.browser
def test_record_tab_screenshot(rig, recording, artifacts):
    """One page load: the Record tab while a replay plays, and the Analysis tab, photographed."""
    if not Path("/usr/bin/chromium").exists():
        pytest.skip("no /usr/bin/chromium")
    from playwright.sync_api import sync_playwright

    from groundstation.ground.ui.screenshot import CHROMIUM, CHROMIUM_ARGS

    dash, remote = rig
    panel: RecordPanel = dash.extra["Record"]
    rep = Replayer(remote, recording, vehicle_id=REPLAY_VID, exit_at_end=False, speed=0.25).start()
    try:
        assert wait_for(lambda: (t := dash.fleet.get(REPLAY_VID)) is not None and t.latest is not None
                        and t.latest.source == "replay", 15.0)
        dash.link_panel.picker.value = REPLAY_VID
        with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
            ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                                                       viewport={"width": 1280, "height": 800})
            try:
                page = ctx.new_page()
                page.goto(dash.url)
                page.get_by_role("tab", name="Record").wait_for(timeout=90_000)
                notice = page.locator(".mantine-Notification-root", has_text="Software WebGL")
                if notice.count():
                    notice.first.locator("button").click()
                panel.folder.value = str(recording.parent)
                panel.record.value = True  # recording while the replay plays: both sections live
                assert wait_for(lambda: panel.recording, 5.0)
                _click(page, page.get_by_role("tab", name="Record"))
                panel.position.value = 0.0  # from the start, so that it is playing in the picture
                panel.play.value = True
                banner = page.get_by_text("REPLAY", exact=False).first
                banner.wait_for(timeout=15_000)
                page.get_by_role("button", name="Stop recording").wait_for(state="visible", timeout=10_000)
                assert banner.is_visible()
                page.wait_for_timeout(800)
                page.screenshot(path=str(artifacts / "record_tab.png"))
                panel.stop.value = True
                assert wait_for(lambda: not panel.recording, 10.0)
                _click(page, page.get_by_role("tab", name="Analysis"))
                page.get_by_text("Run the paper's experiments").first.wait_for(timeout=10_000)
                page.wait_for_timeout(800)
                page.screenshot(path=str(artifacts / "analysis_tab.png"))
            finally:
                ctx.close()
        assert (artifacts / "record_tab.png").stat().st_size > 10_000
        assert panel.replay_status(REPLAY_VID) is not None
    finally:
        rep.close()
        dash.link_panel.picker.value = "boxfish1"


def test_closing_the_analysis_tab_aborts_a_running_report(rig, tmp_path):
    """Runs after the screenshot: the panel cannot run again once closed."""
    dash, _ = rig
    panel: AnalysisPanel = dash.extra["Analysis"]
    panel.out.value = str(tmp_path / "aborted")
    assert panel.start()
    assert wait_for(lambda: len(panel.progress_log) >= 1, 60.0)
    t0 = time.monotonic()
    panel.close()
    assert panel.done.is_set() and not panel.running and panel.error == "cancelled"
    assert time.monotonic() - t0 < 30.0
    assert not (tmp_path / "aborted" / "summary.json").exists()  # it stopped before writing the report
    assert not panel.run.disabled and not panel.bar.visible


def test_stopping_the_dashboard_finishes_a_running_recording(tmp_path):
    """The ground station's own heartbeat is bus traffic too: record it, then stop the dashboard."""
    bus = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{free_port()}",)))
    dash = Dashboard(bus, "gs-rectest2", UiConfig(port=free_port())).start()
    try:
        panel: RecordPanel = dash.extra["Record"]
        panel.folder.value = str(tmp_path)
        panel.record.value = True
        assert wait_for(lambda: (r := panel.recorder) is not None and r.stats.written >= 3, 10.0)
    finally:
        dash.stop()
        assert wait_for(lambda: not panel.recording, 5.0)
        bus.close()
    t0, t1, counts = recording_span(panel.last_path)  # from the MCAP summary: the file was finished
    assert counts.get(protocol.gs_hb_key("gs-rectest2"), 0) >= 3 and t1 > t0
