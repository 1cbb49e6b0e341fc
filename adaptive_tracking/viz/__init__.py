"""Visualization of runs with meshcat: self-contained HTML replays (`viz.replay`), a live view
streamed to a loopback meshcat server (`viz.live`), and the scene helpers both share
(`viz.scene`: visual models, meshes, paths, labels, a server-less scene recorder), the run's
figures (`viz.figures`, matplotlib) and the HTTP server of runs and studies (`viz.server`).

Import the submodules directly; this package imports nothing heavy by itself."""
