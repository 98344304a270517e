"""``psmc-tuner log record``: an identification log from the simulator, as CSV and MCAP.

The preset's plant (its mass or inertia, friction, gravity mode; environment and hand left
out: the excitation runs in free space, so the log's force is the sensor's reading of
nothing but its noise) is driven in closed loop by the preset's servo, which tracks an
exciting reference around the start pose: a sum of sines per joint (periods from 0.3 to
3 s, different for every joint, amplitude ``amplitude`` [m or rad] for the slowest (0.3 m
or 0.5 rad by default: fast enough that viscous friction shows against Coulomb), falling as
1/frequency). The log holds what a robot's controller would record: the time, the
positions and velocities, the servo's τ (with ``gravity = "compensated"`` the plant adds
g(q) itself, as the robot's firmware would; the log has the servo's part), the sensed force.

Options that make the log a real robot's, for testing the fit on what it does not assume:

- ``noise_q``, ``noise_v``: Gaussian noise on the logged positions and velocities (seeded);
  the force sensor's noise is the preset's ``[sensor] noise_std``.
- ``delay``: the logged measurements lag the logged τ by this many samples.
- ``stribeck = (ratio, v_s)``: the plant's friction is Stribeck's law instead of Coulomb's,
  ``F(v) = F_c (1 + (ratio - 1) exp(-(v / v_s)²))``: the breakaway force is ``ratio · F_c``,
  falling to ``F_c`` above ``v_s`` [m/s or rad/s]. It is applied through the plant's
  ``set_coulomb`` before each step, at the current velocity (the bound of the implicit
  friction law, so sticking stays exact).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from app.io.presets import build_plant
from app.logs.log import Log
from controllers import make_controller

#: Excitation frequencies [Hz] of joint 1; joint i uses these times (1 + 0.13 i).
BASE_FREQUENCIES = (0.33, 0.71, 1.37, 2.3, 3.1)


@dataclasses.dataclass(frozen=True)
class RecordOptions:
    duration: float = 60.0
    amplitude: float | None = None  # None: 0.3 m (1-DOF) or 0.5 rad (arm)
    noise_q: float = 0.0
    noise_v: float = 0.0
    delay: int = 0
    stribeck: tuple[float, float] | None = None
    seed: int = 0


def free_space_preset(preset):
    """The preset without environment, hand motion or floor (the excitation's conditions)."""
    plant = dict(preset.plant)
    if plant.get("kind") == "arm":
        plant["ground"] = False
    return preset.replace(environment={"kind": "none"}, plant=plant)


def reference(t: np.ndarray, p0: np.ndarray, amplitude: float) -> np.ndarray:
    """The exciting reference ``(len(t), n)`` around ``p0`` (module docstring)."""
    n = len(p0)
    out = np.tile(p0, (len(t), 1)).astype(float)
    for i in range(n):
        for k, f in enumerate(BASE_FREQUENCIES):
            fi = f * (1.0 + 0.13 * i)
            a = amplitude * BASE_FREQUENCIES[0] / fi
            out[:, i] += a * np.sin(2 * np.pi * fi * t + 1.7 * k + 0.9 * i)
        out[:, i] -= out[0, i] - p0[i]  # start on p0
    return out


def record(preset, options: RecordOptions = RecordOptions()) -> Log:
    """Run the excitation on ``preset``'s plant and return the log (module docstring)."""
    preset = free_space_preset(preset)
    plant = build_plant(preset)
    plant.reset()
    arm = preset.plant["kind"] == "arm"
    dt = preset.dt
    n_steps = int(round(options.duration / dt))
    if n_steps < 3:
        raise ValueError(f"--duration {options.duration:g} s is shorter than 3 samples")
    dof = plant.dof
    amp = options.amplitude if options.amplitude is not None else (0.5 if arm else 0.3)
    p0 = np.array(plant.position(), float)
    t = dt * np.arange(n_steps)
    p_d = reference(t, p0, amp)
    servo = make_controller(preset.variant, preset.gains, dt, dof)
    servo.reset(p0, p0)
    q = np.empty((n_steps, dof))
    v = np.empty((n_steps, dof))
    tau = np.empty((n_steps, dof))
    f = np.empty((n_steps, dof))
    fc0 = np.array(plant.coulomb if arm else [plant.params.coulomb], float)
    ratio, v_s = options.stribeck if options.stribeck else (1.0, 1.0)
    for k in range(n_steps):
        pk = plant.position()
        vk = plant.v[plant.active] if arm else np.array([plant.velocity_scalar()])
        q[k], v[k], f[k] = pk, vk, plant.measured_force()
        if options.stribeck:
            bound = fc0 * (1.0 + (ratio - 1.0) * np.exp(-((vk / v_s) ** 2)))
            plant.set_coulomb(bound if arm else float(bound[0]))
        tau[k] = servo.step(p_d[k], pk)
        plant.step(tau[k] if arm else tau[k])
        if not plant.is_finite():
            raise ValueError(f"the excitation diverged at t = {t[k]:.3f} s; lower --amplitude")
    d = int(options.delay)
    if d:
        q = np.vstack([np.repeat(q[:1], d, 0), q[:-d]])
        v = np.vstack([np.repeat(v[:1], d, 0), v[:-d]])
        f = np.vstack([np.repeat(f[:1], d, 0), f[:-d]])
    rng = np.random.default_rng(options.seed)
    if options.noise_q:
        q = q + rng.normal(0.0, options.noise_q, q.shape)
    if options.noise_v:
        v = v + rng.normal(0.0, options.noise_v, v.shape)
    names = list(plant.joint_names) if arm else ["base"]
    return Log(
        t=t,
        q=q,
        v=v,
        tau=tau,
        f=f,
        source=f"record({preset.name})",
        joint_names=names[:dof],
        position_unit="rad" if arm else "m",
    )
