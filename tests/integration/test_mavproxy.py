"""MAVProxy, an independent ground station, against the SITL (headless, driven with pexpect), while the
bridge puts the same vehicle on the bus: what MAVProxy sets, the dashboard sees."""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

import pytest

from groundstation.infra import protocol
from groundstation.infra.bus import BusConfig, open_session
from tests.support.bus import Watch
from tests.support.child import Child, wait_until
from tests.support.ports import free_port, free_udp_port

pexpect = pytest.importorskip("pexpect")
MAVPROXY = Path(sys.executable).parent / "mavproxy.py"
if not MAVPROXY.exists():
    found = shutil.which("mavproxy.py")
    MAVPROXY = Path(found) if found else MAVPROXY
pytestmark = pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed (pip install --no-deps MAVProxy)")


def test_mavproxy_downloads_parameters_sets_one_and_shows_attitude(tmp_path) -> None:
    zport, mport = free_port(), free_udp_port()
    bus = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{zport}",)))
    watch = Watch(bus)
    sitl = Child.boxfish("sitl", "--mavlink", f"udpin:127.0.0.1:{mport}")
    bridge = Child.boxfish("bridge", "--mavlink", f"udpout:127.0.0.1:{mport}", "--connect", f"tcp/127.0.0.1:{zport}")
    mp = None
    try:
        log = (tmp_path / "mavproxy.log").open("w")
        t_start = time.monotonic()
        mp = pexpect.spawn(sys.executable, [str(MAVPROXY), f"--master=udpout:127.0.0.1:{mport}", "--no-state"],
                           cwd=str(tmp_path), encoding="utf-8", timeout=40, env={"HOME": str(tmp_path),
                                                                                  "PATH": "/usr/bin:/bin"})
        mp.logfile_read = log
        mp.expect("online system 1")
        t_online = time.monotonic()
        mp.expect(r"Received (\d+) parameters", timeout=10)
        t_params = time.monotonic()
        count = int(mp.match.group(1))
        # The whole download, MAVFTP attempt (NAKed) included, well within 5 s of the vehicle showing up.
        assert t_params - t_online < 5.0, (t_params - t_online, t_online - t_start)
        print(f"MAVProxy: online {t_online - t_start:.2f} s after start, "
              f"{count} parameters {t_params - t_online:.2f} s later")
        assert wait_until(lambda: watch.is_alive() and watch.last() is not None, 40.0), bridge.output()

        assert count == len(bus.get(protocol.param_list_selector("boxfish1"), timeout=5.0))
        mp.sendline("param set ROLL_KP 1.7")
        mp.sendline("param show ROLL_KP")
        mp.expect(r"ROLL_KP\s+1\.7")
        # Seen on the bus: the bridge answers with the vehicle's value.
        pv = wait_until(lambda: (lambda r: r if r.value == pytest.approx(1.7, abs=1e-6) else None)(
            bus.get(protocol.param_key("boxfish1", "ROLL_KP"), timeout=3.0)[0].decode(protocol.ParamValue)), 5.0)
        assert pv, "MAVProxy's set never showed on the bus"

        mp.sendline("status ATTITUDE")
        mp.expect(r"ATTITUDE \{time_boot_ms : (\d+), roll : (-?[0-9.e-]+)")
        assert abs(float(mp.match.group(2)) - watch.last().roll) < 0.1
    finally:
        if mp is not None:
            mp.sendline("exit")
            try:
                mp.expect(pexpect.EOF, timeout=5)
            except Exception:
                pass
            mp.terminate(force=True)
        bridge.stop()
        sitl.stop()
        bus.close()
    assert "Traceback" not in sitl.output(), sitl.output()
