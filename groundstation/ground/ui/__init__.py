"""The Viser dashboard (`boxfish ui`, started by groundstation.cli.ui): state flows in from the bus only.

Modules, one job each:
  dashboard.py     layout and the UI loop (scene 50 Hz, charts 20 Hz, status 10 Hz)
  gateway.py       the dashboard's bus side: telemetry in (groundstation.ground.telemetry), setpoints / sim
                   commands / parameters out
  selection.py     the one vehicle every panel follows
  context.py       what every panel gets: the gateway, the fleet view, the selection, a worker pool
  scene.py         tank, boxfish with flapping fins, truth ghost, trail, camera presets
  plots.py         uPlot charts over a 10 s window
  panels/          status card + banners (status.py), Control, Gains (live tuning), Sim, View, and the
                   Auto-tune, Fleet, Record and Analysis tabs
  origin_guard.py  same-origin websocket check (viser has none), no share tunnel
  assets.py        the generated mesh and palette of web_assets/
  screenshot.py    the README picture
"""
