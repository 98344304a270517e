"""psmc-tuner's application layer: the closed loop, experiments, presets, CLI and web app."""
