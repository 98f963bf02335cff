"""The small script every dashboard page runs: operator keys, gamepads, the page title, and a lighter
3D view for browsers that render WebGL in software.

Why a script: viser 1.1 tells the server about GUI events (clicks, slider moves) but not about key
presses, it does not set the page's title, and the render resolution is the browser's choice. Operators
of QGroundControl and Blue Robotics Cockpit expect Space or Esc to stop the vehicle and the arrow keys
to nudge it, and a browser tab that names the vehicle and its link. The script turns a key into a click
on the dashboard's own, visible button (STOP, a nudge button), so everything the key does goes through
the same GUI callback, the same validation and the same bus message as a mouse click; it changes nothing
else on the page.

Keys (the help line on the main panel says the same):
  Space or Esc       STOP (mode idle). Space is left alone while typing in a text box; Esc always stops.
  Left / Right       heading setpoint -/+ NUDGE_YAW_DEG (Yaw hold)
  Shift+Left / Right roll setpoint -/+ NUDGE_ROLL_DEG (Roll hold)
The arrows are left to a focused slider, tab list or menu (their own keyboard use) and otherwise taken
from viser's keyboard camera (which orbits with them); W/A/S/D/Q/E still move the camera.

Gamepads: the Gamepad API has no change events, so the script polls the pads every PAD_POLL_MS (as a
user-blocking task of the browser's scheduler where it has one: on a page busy with software-WebGL
frames an ordinary timer ran 2x later, benchmarks/bench_gamepad.py) and reports them (index, name,
mapping, axes, buttons; NaN axes as null) as JSON, on change and at most REPORT_HZ, as the value of the
Gamepad tab's hidden button group, through viser's page object as for the light 3D rate; what a report
means is decided on the server (groundstation/ground/ui/gamepad_map.py).

Software WebGL (SwiftShader, llvmpipe: no GPU, a VM, a remote desktop): the script presses the View
tab's "3D updates: Light" for this browser (the button's own GUI message, sent through viser's page
object, so the tab need not be open) (the server then sends its 3D view a few updates a second),
and the 3D view renders at SOFTWARE_DPR of the CSS resolution, viser's own `fixedDpr` URL option, which
the script writes into the address (so it shows, survives a reload, and `?fixedDpr=1` in the address
keeps full resolution and full rate). A software frame costs time per pixel even for an empty scene
(multisampling, the copy to the page), and the page handles no key press while it renders
(docs/design.md "Rendering budget"). The setting goes
through viser's dev-settings store (the one its Dev Settings panel edits: "Device Pixel Ratio" 0.5),
which viser exposes to the page for its end-to-end tests.

How it gets there: viser's RunJavascriptMessage, the message viser itself uses to ship plotly.js to
its pages; it is kept in viser's persistent message buffer, so every page that connects (or
reconnects) runs it once. That message type is internal to viser (checked against 1.1 by the browser
test tests/integration/browser/test_ui_keys_browser.py); if a future viser lacks it the dashboard
works without keys and logs a warning.
"""

from __future__ import annotations

import json
import logging
from typing import TYPE_CHECKING, Any

from groundstation.ground.ui import gamepad_map

if TYPE_CHECKING:
    import viser

log = logging.getLogger(__name__)

STOP_LABEL = "STOP: idle now"
SOFTWARE_DPR = 0.5  # render scale of the 3D view under software WebGL
NUDGE_YAW_DEG = 10.0
NUDGE_ROLL_DEG = 5.0
PAD_POLL_MS = 10  # the Gamepad API has no change events: the page polls the pads this often
NUDGES: dict[str, str] = {  # key -> nudge button label (the button group on the main panel)
    "ArrowLeft": f"yaw -{NUDGE_YAW_DEG:g}°",
    "ArrowRight": f"yaw +{NUDGE_YAW_DEG:g}°",
    "Shift+ArrowLeft": f"roll -{NUDGE_ROLL_DEG:g}°",
    "Shift+ArrowRight": f"roll +{NUDGE_ROLL_DEG:g}°",
}
HELP = (f"Keys: <b>Space</b> / <b>Esc</b> STOP &middot; <b>&larr; &rarr;</b> heading &mp;{NUDGE_YAW_DEG:g}&deg; "
        f"&middot; <b>Shift+&larr; &rarr;</b> roll &mp;{NUDGE_ROLL_DEG:g}&deg;")

_SCRIPT = """
(() => {
  if (window.__boxfishPage) return;  // once per page: the message is replayed on every reconnect
  const STOP = %(stop)s, NUDGES = %(nudges)s, DPR = %(dpr)s, LIGHT = %(light)s;  // LIGHT: [uuid, value]
  const PAD = %(pad)s, PADCFG = %(padcfg)s;
  const WIDGET = "[role=slider],[role=tab],[role=tablist],[role=combobox],[role=listbox],[role=option],"
    + "[role=menu],[role=menuitem],input,textarea,select,[contenteditable=true]";
  const typing = (el) => !!el && (el.isContentEditable || el.tagName === "TEXTAREA"
    || (el.tagName === "INPUT" && !["checkbox", "radio", "button", "range"].includes(el.type)));
  const widget = (el) => !!el && !!el.closest && !!el.closest(WIDGET);
  const button = (label) => {
    for (const b of document.querySelectorAll("button")) {
      if (b.textContent && b.textContent.trim().startsWith(label) && !b.disabled) return b;
    }
    return null;
  };
  let swallowSpaceUp = false;
  const onKey = (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey || e.isComposing) return;
    const t = e.target;
    let label = null;
    if (e.key === "Escape" || (e.key === " " && !typing(t))) label = STOP;
    else if ((e.key === "ArrowLeft" || e.key === "ArrowRight") && !widget(t))
      label = NUDGES[(e.shiftKey ? "Shift+" : "") + e.key];
    if (label === null || label === undefined) return;
    const b = button(label);
    if (b === null) return;
    e.preventDefault();
    e.stopImmediatePropagation();  // not also a camera orbit or a button press
    if (e.key === " ") swallowSpaceUp = true;
    if (!e.repeat || label !== STOP) b.click();
    window.__boxfishPage.pressed.push([e.key, label, Date.now()]);
  };
  window.addEventListener("keydown", onKey, true);
  window.addEventListener("keyup", (e) => {  // a focused button activates on Space's keyup
    if (e.key === " " && swallowSpaceUp) { swallowSpaceUp = false; e.preventDefault(); e.stopImmediatePropagation(); }
  }, true);
  // The tab title: the status card carries data-title ("boxfish1 - LINK OK - Boxfish ground station").
  setInterval(() => {
    const el = document.querySelector("[data-title]");
    const want = el ? el.getAttribute("data-title") : null;
    if (want && document.title !== want) document.title = want;
  }, 500);
  // Software WebGL: render the 3D view at SOFTWARE_DPR (viser's fixedDpr), unless the address sets it.
  const software = () => {
    const c = window.__viserMutable && window.__viserMutable.canvas;
    const gl = c && (c.getContext("webgl2") || c.getContext("webgl"));
    if (!gl) return null;  // no canvas yet
    const ext = gl.getExtension("WEBGL_debug_renderer_info");
    const name = String(gl.getParameter(ext ? ext.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
    return /swiftshader|llvmpipe|softpipe|software|basic render/i.test(name);
  };
  let tries = 0;
  const lighten = setInterval(() => {
    tries += 1;
    const params = new URLSearchParams(location.search);
    const store = window.__viserTestpoints && window.__viserTestpoints.devSettings;
    const soft = software();
    window.__boxfishPage.software = soft;
    if (params.has("fixedDpr") || soft === false || tries > 60) { clearInterval(lighten); return; }
    const m = window.__viserMutable;
    if (soft === null || !store || typeof store.set !== "function" || !m || !m.sendMessage) return;  // not up
    clearInterval(lighten);
    // "3D updates: Light" for this browser: the View tab's button, clicked (the tab need not be open)
    if (LIGHT) m.sendMessage({type: "GuiUpdateMessage", uuid: LIGHT[0], updates: {value: LIGHT[1]}});
    store.set({fixedDpr: DPR});
    const url = new URL(location.href);
    url.searchParams.set("fixedDpr", String(DPR));
    history.replaceState(history.state, "", url);
    window.__boxfishPage.softwareDpr = DPR;
  }, 500);
  window.__boxfishPage = {pressed: [], softwareDpr: null, padSent: []};
  // Gamepads: the pads' state as the value of a hidden button group (PAD: [uuid]), on change, at most
  // every PAD_MS; also while the deadman is held with the heading stick out (the heading setpoint moves).
  if (PAD && navigator.getGamepads) {
    const tok = Math.random().toString(36).slice(2, 10);
    const round = (v) => (typeof v === "number" && Number.isFinite(v)) ? Math.round(v * 1000) / 1000 : null;
    let last = "[]", lastSent = -1e9, seq = 0;
    const poll = () => {
      const m = window.__viserMutable;
      if (!m || !m.sendMessage) return;
      let list;
      try { list = navigator.getGamepads() || []; } catch (e) { return; }
      const pads = [];
      for (const p of list) {
        if (!p || !p.connected || pads.length >= 8) continue;
        pads.push({i: p.index, id: String(p.id).slice(0, 200), m: String(p.mapping || "").slice(0, 40),
                   a: Array.from(p.axes || [], round).slice(0, 32),
                   b: Array.from(p.buttons || [], (b) => (b && b.pressed) ? "1" : "0").join("").slice(0, 64)});
      }
      const body = JSON.stringify(pads), now = performance.now();
      const moving = pads.some((p) => p.b[PADCFG.deadman] === "1" && Math.abs(p.a[PADCFG.yaw] || 0) > PADCFG.deadzone);
      if ((body === last && !moving) || now - lastSent < PADCFG.ms) return;
      last = body; lastSent = now; seq += 1;
      m.sendMessage({type: "GuiUpdateMessage", uuid: PAD[0],
                     updates: {value: JSON.stringify({tok, seq, t: now, pads})}});
      const sent = window.__boxfishPage.padSent;
      sent.push([seq, Date.now()]);
      if (sent.length > 200) sent.splice(0, 100);
    };
    // A busy page (software-WebGL frames) runs ordinary timers late; a user-blocking task runs first.
    const sch = window.scheduler;
    const post = sch && sch.postTask ? sch.postTask.bind(sch) : null;
    const loop = () => { try { poll(); } finally { post(loop, {priority: "user-blocking", delay: PADCFG.poll}); } };
    if (post) post(loop, {priority: "user-blocking", delay: PADCFG.poll}); else setInterval(poll, PADCFG.poll);
  }
})();
"""


def script(light: tuple[str, str] | None = None, pad: str | None = None) -> str:
    """The page script with the dashboard's labels filled in. `light`: (uuid, value) of the button group
    option that asks for light 3D updates for this browser (None: the script does not ask). `pad`: the
    uuid of the Gamepad tab's hidden channel (None: the script reads no gamepad)."""
    cfg = {"deadman": gamepad_map.DEADMAN, "yaw": gamepad_map.YAW_AXIS, "deadzone": gamepad_map.DEADZONE,
           "ms": 1000.0 / gamepad_map.REPORT_HZ, "poll": PAD_POLL_MS}
    return _SCRIPT % {"stop": json.dumps(STOP_LABEL), "nudges": json.dumps(NUDGES, ensure_ascii=False),
                      "dpr": json.dumps(SOFTWARE_DPR),
                      "light": json.dumps(list(light) if light else None, ensure_ascii=False),
                      "pad": json.dumps([pad] if pad else None), "padcfg": json.dumps(cfg)}


def install(server: Any, light_button: tuple[Any, str] | None = None,
            pad_channel: viser.GuiButtonGroupHandle | None = None) -> bool:
    """Queue the script for every page of `server` (current and future). `light_button`: (button group
    handle, option) pressed for a software-WebGL browser; `pad_channel`: the hidden button group the
    gamepad reports go to. False if this viser cannot run page scripts."""
    try:
        from viser import _messages

        light = (str(light_button[0]._impl.uuid), light_button[1]) if light_button is not None else None
        pad = str(pad_channel._impl.uuid) if pad_channel is not None else None
        message = _messages.RunJavascriptMessage(source=script(light, pad))
        server.gui._websock_interface.queue_message(message)
    except (ImportError, AttributeError, TypeError) as e:
        log.warning("dashboard keys unavailable (viser has no RunJavascriptMessage: %s); use the buttons", e)
        return False
    return True
