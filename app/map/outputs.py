"""What ``psmc-tuner map``, ``map --vary`` and ``robust`` leave in ``--out``: the result as
``STEM.json`` and its figure as ``STEM.png``, then a summary and the paths written."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable


def write_outputs(out: Path, stem: str, result, plot: Callable[[object, Path], None],
                  summary: str) -> tuple[Path, Path]:
    """Write ``result.to_json()`` to ``out/STEM.json`` and ``plot(result, out/STEM.png)``,
    print ``summary`` and the two paths; return the paths."""
    json_path, png_path = out / f"{stem}.json", out / f"{stem}.png"
    json_path.write_text(json.dumps(result.to_json(), indent=1) + "\n")
    plot(result, png_path)
    print(summary)
    print(f"wrote {json_path}\nwrote {png_path}")
    return json_path, png_path
