"""The small interface every servo shares: reset, step, live-retunable gains."""

from __future__ import annotations

import abc

import numpy as np

from .gains import GainError, Gains, check_dt
from .scalar_step import ScalarStep

#: ``[controller] retune``: the paper's law, or the bumpless retune of controllers.retune.
RETUNE_MODES = ("paper", "bumpless")


class Servo(ScalarStep, abc.ABC):
    """A discrete-time position servo: ``tau(k) = step(p_d(k), p(k))``, ``|tau| <= F``.

    State arrays take the shape given to :meth:`reset`: ``(dof,)`` or ``(batch, dof)``.
    Gains broadcast against that shape.
    """

    #: Gains fields this scheme forces to zero (docs/errata.md's table).
    forced_zero: tuple[str, ...] = ()

    #: What a live gain change does to the state (:data:`RETUNE_MODES`): ``"paper"`` keeps
    #: it (τ jumps); ``"bumpless"`` shifts the integral state at the next step so that τ
    #: there is what the old gains would have output (:mod:`controllers.retune`).
    retune: str = "paper"

    def __init__(self, gains: Gains, dt: float, dof: int = 1) -> None:
        if not isinstance(gains, Gains):
            raise GainError(f"gains must be a controllers.Gains, got {type(gains).__name__}")
        if int(dof) != dof or dof < 1:
            raise GainError(f"dof must be a positive integer, got {dof!r}")
        self.dt = check_dt(dt)
        self.dof = int(dof)
        self._shape: tuple[int, ...] | None = None
        self.gains = gains

    # -- gains ---------------------------------------------------------------------------
    @property
    def gains(self) -> Gains:
        """The gains as given; the scheme's forced zeros live in :attr:`effective_gains`."""
        return self._gains

    @gains.setter
    def gains(self, gains: Gains) -> None:
        if not isinstance(gains, Gains):
            raise GainError(f"gains must be a controllers.Gains, got {type(gains).__name__}")
        effective = (
            gains.replace(**{n: 0.0 for n in self.forced_zero}) if self.forced_zero else gains
        )
        if self._shape is not None:
            self._check_broadcast(effective, self._shape)
        bumpless = (self.retune == "bumpless" and self._shape is not None
                    and getattr(self, "_bumpless_old", None) is None
                    and hasattr(self, "effective_gains"))
        old = self._coefficient_set() if bumpless else None
        self._update_coefficients(effective)  # may refuse: then the old gains stay in force
        self._gains = gains
        self.effective_gains = effective
        if old is not None:  # the next step matches τ to these (controllers.retune)
            self._bumpless_old = old

    def set_retune(self, mode: str) -> None:
        """``"paper"`` (default) or ``"bumpless"``: what the next gain changes do."""
        if mode not in RETUNE_MODES:
            raise GainError(f"retune = {mode!r}; allowed: {', '.join(RETUNE_MODES)}")
        self.retune = mode
        if mode == "paper":
            self._bumpless_old = None

    def _clear_outputs(self) -> None:
        """At a reset: ``sigma`` and ``tau_star`` to zero, no bumpless retune pending."""
        self.sigma = np.zeros(self._shape)
        self.tau_star = np.zeros(self._shape)
        self._bumpless_old = None

    def _error(self, p_d, p) -> tuple[np.ndarray, np.ndarray]:
        """``(p_d, e)`` of a step, ``e = p_d − p``, with ``p_d`` a float copy (kept as history:
        the caller may reuse its buffer), after a pending bumpless retune is applied
        (:mod:`controllers.retune`)."""
        p_d = np.array(p_d, dtype=float)
        e = p_d - p
        if self._bumpless_old is not None:
            old, self._bumpless_old = self._bumpless_old, None
            self._bumpless(old, p_d, e)
        return p_d, e

    def _coefficient_set(self) -> dict:
        """The coefficients in force (what a bumpless retune compares the new ones with)."""
        return {}

    def _check_broadcast(self, gains: Gains, shape: tuple[int, ...]) -> None:
        for name, value in gains.as_dict().items():
            try:
                out = np.broadcast_shapes(np.shape(value), shape)
            except ValueError:
                out = None
            if out != shape:
                raise GainError(
                    f"gain {name} with shape {np.shape(value)} does not broadcast to the "
                    f"state shape {shape}"
                )

    def _state_shape(self, p_d0, p0) -> tuple[np.ndarray, np.ndarray]:
        p_d0 = np.array(p_d0, dtype=float, ndmin=1)
        p0 = np.array(p0, dtype=float, ndmin=1)
        if p_d0.shape != p0.shape:
            raise ValueError(f"p_d0 shape {p_d0.shape} differs from p0 shape {p0.shape}")
        if p0.ndim > 2 or p0.shape[-1] != self.dof:
            raise ValueError(
                f"state must have shape ({self.dof},) or (batch, {self.dof}), got {p0.shape}"
            )
        if not (np.all(np.isfinite(p_d0)) and np.all(np.isfinite(p0))):
            raise ValueError("p_d0 and p0 must be finite")
        self._check_broadcast(self.effective_gains, p0.shape)
        self._shape = p0.shape
        return p_d0, p0

    # -- the law -------------------------------------------------------------------------
    @abc.abstractmethod
    def _update_coefficients(self, gains: Gains) -> None:
        """Precompute what the step needs from the gains."""

    @abc.abstractmethod
    def reset(self, p_d0, p0) -> None:
        """Start "at rest" (docs/errata.md): past p_d equal p_d0, past errors equal p_d0 - p0."""

    @abc.abstractmethod
    def step(self, p_d, p) -> np.ndarray:
        """One sample: return tau(k) from p_d(k) and p(k) (same shape as the state)."""

    @abc.abstractmethod
    def step_scalar(self, p_d: float, p: float) -> float:
        """Plain-float fast path of :meth:`step` for one scalar lane (dof = 1, no batch)."""

    def _scalar_gain(self, name: str) -> float:
        value = getattr(self.effective_gains, name)
        return float(np.asarray(value).reshape(-1)[0])
