"""rerun's viewer with its usage analytics off (no phone-home).

The ``rerun`` binary (the web viewer's server of ``--rerun serve``, the native viewer of
``--rerun spawn``) sends usage events to rerun's telemetry host unless its config file
(``$XDG_CONFIG_HOME/rerun/analytics.json``) says ``"analytics_enabled": false``; on its
first run it also writes an analytics id and session files under the home directory
(``~/.config/rerun``, ``~/.local/share/rerun/analytics``). Setting the variable
``RERUN_ANALYTICS`` changes none of that (checked with rerun 0.46). So the children get a
private config folder of this tool's, holding a config with analytics disabled, through
``XDG_CONFIG_HOME`` and ``XDG_DATA_HOME``: they read it, send nothing, write nothing under
the user's home. The SDK in this process writes no analytics files itself.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path


def analytics_dir() -> Path:
    """This user's private folder for the viewer's config and data (created, mode 700)."""
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    root = Path(tempfile.gettempdir()) / f"psmc-tuner-rerun-{uid}"
    (root / "config" / "rerun").mkdir(parents=True, exist_ok=True, mode=0o700)
    (root / "data").mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(root, 0o700)
    return root


def analytics_off_env(base: dict | None = None) -> dict:
    """``base`` (default ``os.environ``) plus what starts a ``rerun`` binary with analytics
    off: ``XDG_CONFIG_HOME`` / ``XDG_DATA_HOME`` at :func:`analytics_dir`, whose
    ``rerun/analytics.json`` disables analytics (written if missing or different)."""
    root = analytics_dir()
    config = root / "config" / "rerun" / "analytics.json"
    wanted = {
        "analytics_enabled": False,
        "analytics_id": "0" * 32,  # fixed: no per-user id is made up
        "metadata": {},
        "config_file_path": str(config),
        "data_dir_path": str(root / "data" / "rerun" / "analytics"),
    }
    try:
        current = json.loads(config.read_text())
    except (OSError, ValueError):
        current = None
    if current != wanted:
        tmp = config.with_suffix(".tmp")
        tmp.write_text(json.dumps(wanted))
        tmp.replace(config)
    env = dict(os.environ if base is None else base)
    env["XDG_CONFIG_HOME"] = str(root / "config")
    env["XDG_DATA_HOME"] = str(root / "data")
    return env
