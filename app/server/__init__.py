"""The web app: a viser server (scene, panel, one class per tab) around a headless Simulation.

>>> from app.sim import Simulation                 # pure loop + state, no viser (app/sim/)
>>> from app.server.app import serve, TunerApp     # the viser side
"""
