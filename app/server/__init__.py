"""The web app: a viser server (scene, panel) around a headless Simulation.

>>> from app.sim import Simulation          # pure loop + state, no viser
>>> from app.server.app import serve, TunerApp     # the viser side
"""
