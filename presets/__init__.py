"""Shipped presets (TOML data only). ``PRESET_DIR`` is where they live."""

from pathlib import Path

PRESET_DIR = Path(__file__).resolve().parent
