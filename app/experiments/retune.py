"""The README's figure of the bumpless retune: Exp. I on the pole (PSMC2+AFF), K ×2 and
L ×0.5 at t = 2.25 s, mid-contact, with ``retune = "paper"`` and ``"bumpless"``
(:mod:`controllers.retune`), next to the run without a retune.

    python -m app.experiments.retune --out docs/retune.png
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

import numpy as np

from app.io.presets import build_lanes, load_preset

SWITCH_T = 2.25


def run(preset_name: str = "exp1-pole", variant: str = "psmc2+aff", switch_t: float = SWITCH_T,
        duration: float = 3.0) -> dict[str, dict[str, np.ndarray]]:
    """τ and f of three runs: ``none`` (no retune), ``paper`` and ``bumpless``."""
    pr = load_preset(preset_name)
    n, k_s = int(round(duration / pr.dt)), int(round(switch_t / pr.dt))
    out = {}
    for mode in ("none", "paper", "bumpless"):
        lane = build_lanes(pr, variants=[variant])[0]
        lane.reset()
        lane.servo.set_retune("paper" if mode == "none" else mode)
        g = lane.servo.gains
        tau, f = np.empty(n), np.empty(n)
        for k in range(n):
            if k == k_s and mode != "none":
                lane.servo.gains = g.replace(K=2 * g.K, L=0.5 * g.L)
            s = lane.step(k * pr.dt)
            tau[k], f[k] = float(s.tau[0]), float(s.f[0])
        out[mode] = {"t": np.arange(n) * pr.dt, "tau": tau, "f": f, "F": float(g.F)}
    return out


def plot(runs: dict, path: Path, switch_t: float = SWITCH_T) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 5.2), sharex=True)
    style = {"none": ("0.6", "--", "no retune"),
             "paper": ("tab:red", "-", 'retune = "paper" (default): τ jumps'),
             "bumpless": ("tab:blue", "-", 'retune = "bumpless": τ continuous')}
    lo, hi = switch_t - 0.08, switch_t + 0.22
    for mode, r in runs.items():
        c, ls, label = style[mode]
        m = (r["t"] >= lo) & (r["t"] <= hi)
        axes[0].plot(r["t"][m], r["tau"][m], color=c, ls=ls, lw=1.4, label=label)
        axes[1].plot(r["t"][m], r["f"][m], color=c, ls=ls, lw=1.4)
    k = int(round(switch_t / (runs["paper"]["t"][1] - runs["paper"]["t"][0])))
    jump = runs["paper"]["tau"][k] - runs["none"]["tau"][k]
    keep = runs["bumpless"]["tau"][k] - runs["none"]["tau"][k]
    for ax in axes:
        ax.axvline(switch_t, color="k", lw=0.8, alpha=0.5)
        ax.grid(alpha=0.3)
    F = runs["paper"]["F"]
    axes[0].set_ylim(-F * 1.1, F * 1.1)
    axes[0].set_ylabel("τ [N]  (|τ| ≤ F = %g N)" % F)
    axes[1].set_ylabel("f [N]")
    axes[1].set_xlabel("t [s]")
    axes[0].set_title(f"Exp. I, pole, PSMC2+AFF: K ×2 and L ×0.5 at t = {switch_t} s\n"
                      f"τ at the switch − τ without retune: {jump:+.2f} N (paper), "
                      f"{keep:+.1e} N (bumpless)", fontsize=9)
    axes[0].legend(fontsize=8, loc="upper right", framealpha=0.95)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.experiments.retune", description=__doc__)
    p.add_argument("--out", default="retune.png", help="PNG to write")
    args = p.parse_args(argv)
    runs = run()
    plot(runs, Path(args.out))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
