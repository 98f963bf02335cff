"""The Viser dashboard (`boxfish ui`): state flows in from the bus only.

Modules, one job each:
  app.py           the `ui` subcommand (in-process simulator unless --connect)
  dashboard.py     layout and the UI loop (scene 50 Hz, charts 20 Hz, status 10 Hz)
  link.py          the only bus contact: telemetry in, setpoints / sim commands / parameters out
  state.py         per-vehicle ring buffers and link statistics, the one vehicle `Selection`
  scene.py         tank, boxfish with flapping fins, truth ghost, trail, camera presets
  plots.py         uPlot charts over a 10 s window
  panels/          link card + banners, Control, Tuning, Sim and View tabs
  origin_guard.py  same-origin websocket check (viser has none), no share tunnel
  assets.py        the generated mesh and palette of web_assets/
  screenshot.py    the README picture
"""
