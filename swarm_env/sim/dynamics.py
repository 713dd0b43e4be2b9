"""Beyond the paper's idealised model: noisy ranges, asynchronous activation, no shield.

The paper's guarantee holds for exact ranges, synchronous rounds and a shield that is always on.
``Dynamics`` holds the options that relax each of these; its defaults are the idealised model
itself, bit for bit. Every adapter (the PettingZoo env, the vector env, the studies, ``train``,
the CLI) takes them, validated here once.

==================  ==========  ==================================================================
option              default     meaning
==================  ==========  ==================================================================
``range_noise``     ``0``       sigma, in units of V, at most 1: each agent measures each
                                visible neighbour's range itself, every round, independently (the
                                two ends of an edge see different values)
``noise_model``     gaussian    ``"gaussian"``: range + sigma V Z; ``"multiplicative"``: range
                                (1 + sigma Z); ``"quantized"``: the range rounded to the nearest
                                multiple of sigma V (halves up; no randomness)
``noise_margin``    ``0``       kappa, at most 10 (and kappa sigma < 1): the robust radius
                                ``r = (V - d_max_measured - kappa sigma V) / 2``, clipped at 0
``activation``      ``1``       p in (0, 1]: each round each agent moves with probability p, the
                                others stay; ``"sequential"``: one agent per round, drawn
                                uniformly
``shield``          ``True``    False: a request's length is the fraction of ``max_step`` that the
                                agent moves, with no certified cap; edges can break
``max_step``        ``0.5``     the step of ``shield=False``, in units of V (0.5 is the largest
                                certified radius, that of an agent with no neighbour); only with
                                ``shield=False``
==================  ==========  ==================================================================

What stays true
---------------
* Who is visible is always decided by the true distance. Measured ranges are clipped to
  ``[0, V]``: a neighbour in view is within V, so a reading above V says no more than V does,
  and the observation spaces stay those of the idealised model.
* Edges are counted on the true positions; every lost edge is counted (``edges_lost``), and
  connectivity is recounted whenever an edge is lost (or gained while disconnected).
* **Asynchrony keeps the shield exact.** The certified radius bounds each agent's displacement
  whatever the others do; an agent that stays has displacement 0, less than its radius, so the
  argument (a visible pair at distance ``d`` ends at most ``d + r_i + r_j <= V`` apart) holds
  for any subset of movers, and the exact no-loss check runs as in the synchronous model.
* **Noise breaks the proof,** so the environment is honest about it: the exact no-loss check
  (which reads true positions no robot has) is off whenever ``range_noise > 0``, and the radius
  applied is the one computed from the measured ranges, the same ones the agent observes.

The margin's loss bound (Gaussian noise)
----------------------------------------
Take a visible pair ``i, j`` at true distance ``d = V - delta``, measured ``m_ij = d + e_ij`` and
``m_ji = d + e_ji`` (independent, standard deviation ``sigma V``). ``d_max`` measured is at least
``m_ij``, so ``r_i <= max(0, (delta - e_ij - kappa sigma V) / 2)``, and likewise for ``j``; the
pair ends at most ``d + r_i + r_j`` apart. If both radii are positive that exceeds ``V`` only when
``(e_ij + e_ji) / 2 < -kappa sigma V``; if only ``r_i`` is, only when ``e_ij < -kappa sigma V -
delta``. Either way one of the two errors is below ``-kappa sigma V``, so per edge and round

    P(loss) <= 1 - (1 - Phi(-kappa))^2  (about 2 Phi(-kappa); ``loss_bound``)

with ``Phi`` the standard normal distribution function: 0.75, 0.29, 0.045, 2.7e-3, 6.3e-5 and
2.0e-9 for kappa = 0, 1, 2, 3, 4, 6. It is a worst case (an edge at exactly ``V``, the farthest
neighbour of both ends, and moves straight apart); random directions lose far less. Clipping and
the band's margin only shrink radii, so they keep the bound. The same holds for
``"multiplicative"`` (its error ``sigma d Z`` is below ``-kappa sigma V`` with probability at most
``Phi(-kappa)``). For ``"quantized"`` each error lies in ``(-sigma V / 2, sigma V / 2]``, so
``kappa >= 1/2`` certifies every move (up to the floating-point rounding of the radius).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env import checks
from swarm_env.sim import kernels

__all__ = [
    "MAX_NOISE_MARGIN",
    "MAX_RANGE_NOISE",
    "NOISE_MODELS",
    "SEQUENTIAL",
    "Dynamics",
    "check_noise_margin",
    "check_range_noise",
    "loss_bound",
]

NOISE_MODELS = ("gaussian", "multiplicative", "quantized")
SEQUENTIAL = "sequential"
"""The ``activation`` that moves one agent per round, drawn uniformly."""
DEFAULT_MAX_STEP = 0.5

MAX_RANGE_NOISE = 1.0
"""The largest ``range_noise`` (sigma, units of V). Noise of sigma V beyond the visibility radius
itself leaves no information in a range: a reading, clipped to ``[0, V]``, is then mostly 0 or
V whatever the distance (and ``quantized`` rounds every range to 0 or V), so every neighbour
reads as at the edge of view or on top of the agent."""
MAX_NOISE_MARGIN = 10.0
"""The largest ``noise_margin`` (kappa, a count of the noise's standard deviations). At kappa = 10
the margin's loss bound is already 1.5e-23 per edge and round (``loss_bound``); a larger kappa
only shrinks every certified radius further. Besides, ``kappa sigma`` must stay below 1: a margin
``kappa sigma V`` of the whole visibility radius leaves no agent a radius above 0."""

_WHY = {
    "range_noise": "noise larger than the visibility radius V makes every measured range "
    "meaningless (a reading is clipped to [0, V] whatever the distance)",
    "noise_margin": "kappa counts standard deviations of the noise, and at 10 the loss bound is "
    "already 1.5e-23 per edge and round; a larger margin only shrinks every radius",
}


def check_range_noise(name: str, value: Any) -> float:
    """``range_noise`` checked: a finite number in ``[0, MAX_RANGE_NOISE]`` (units of V)."""
    return checks.bounded(name, value, MAX_RANGE_NOISE, _WHY["range_noise"], " (units of V)")


def check_noise_margin(name: str, value: Any) -> float:
    """``noise_margin`` checked: a finite number in ``[0, MAX_NOISE_MARGIN]``."""
    return checks.bounded(name, value, MAX_NOISE_MARGIN, _WHY["noise_margin"])


@dataclass(frozen=True)
class Dynamics:
    """How a round departs from the idealised model (the defaults are that model exactly).

    See the module docstring for each option. ``max_step`` is ``None`` with the shield on and
    resolved to 0.5 without it. Options that mean nothing in the setting given are refused with
    a ValueError that says why (a ``noise_margin`` or a ``noise_model`` without noise, a
    ``noise_margin`` or ``max_step`` that the shield setting ignores).
    """

    range_noise: float = 0.0
    noise_model: str = "gaussian"
    noise_margin: float = 0.0
    activation: float | str = 1.0
    shield: bool = True
    max_step: float | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: the checked values replace the given ones
        set_(self, "range_noise", check_range_noise("range_noise", self.range_noise))
        if self.noise_model not in NOISE_MODELS:
            raise ValueError(
                f"noise_model must be one of {', '.join(map(repr, NOISE_MODELS))}; "
                f"got {self.noise_model!r}"
            )
        set_(self, "noise_margin", check_noise_margin("noise_margin", self.noise_margin))
        set_(self, "activation", _activation(self.activation))
        if not isinstance(self.shield, (bool, np.bool_)):
            raise ValueError(f"shield must be True or False, got {self.shield!r}")
        set_(self, "shield", bool(self.shield))
        if self.range_noise == 0.0:
            if self.noise_model != "gaussian":
                raise ValueError(
                    f"noise_model={self.noise_model!r} has no effect with range_noise=0; "
                    "give range_noise > 0"
                )
            if self.noise_margin > 0.0:
                raise ValueError(
                    "noise_margin has no effect with range_noise=0 (the margin is kappa sigma V)"
                )
        if self.noise_margin * self.range_noise >= 1.0:
            raise ValueError(
                f"noise_margin * range_noise must be below 1, got {self.noise_margin:g} * "
                f"{self.range_noise:g}: the margin kappa sigma V would be the whole visibility "
                "radius, so no agent's certified radius would ever be above 0 (none would move)"
            )
        if self.shield:
            if self.max_step is not None:
                raise ValueError(
                    "max_step applies only with shield=False (with the shield an agent's step "
                    "is its certified radius)"
                )
        else:
            if self.noise_margin > 0.0:
                raise ValueError(
                    "noise_margin shrinks the certified radius, which shield=False does not "
                    "apply; leave it at 0"
                )
            step = DEFAULT_MAX_STEP if self.max_step is None else self.max_step
            if isinstance(step, bool) or not isinstance(step, numbers.Real):
                raise ValueError(f"max_step must be a real number in (0, 1], got {step!r}")
            try:
                inside = 0.0 < float(step) <= 1.0
            except OverflowError:  # an integer past a float's range
                inside = False
            if not inside:
                raise ValueError(
                    f"max_step must lie in (0, 1] (units of V), got {checks.shown(step)}"
                )
            set_(self, "max_step", float(step))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The option names, which are also the environment's keywords."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_options(cls, options) -> Dynamics:
        """The dynamics of a mapping of environment options (missing keys take defaults)."""
        return cls(**{k: options[k] for k in cls.names() if k in options})

    def options(self) -> dict[str, Any]:
        """The options as keywords (``Dynamics(**d.options()) == d``)."""
        return {name: getattr(self, name) for name in self.names()}

    @property
    def ideal(self) -> bool:
        """The paper's model: exact ranges, synchronous rounds, the shield on."""
        return self.exact and self.activation == 1.0

    @property
    def exact(self) -> bool:
        """The shield acts on exact ranges, so its no-loss check runs and no edge is lost."""
        return self.shield and self.range_noise == 0.0

    @property
    def noisy(self) -> bool:
        """Ranges are measured with noise."""
        return self.range_noise > 0.0

    @property
    def random_noise(self) -> bool:
        """The noise is drawn (gaussian or multiplicative), not a function of the ranges."""
        return self.noisy and self.noise_model != "quantized"

    @property
    def sensor_margin(self) -> float:
        """``kappa sigma``, in units of V: what the robust radius takes off ``V - d_max``."""
        return self.noise_margin * self.range_noise

    def describe(self) -> dict[str, Any]:
        """The options that differ from the idealised model's (empty for it)."""
        return {k: v for k, v in self.options().items() if v != getattr(IDEAL, k)}

    # -- the random parts of a round ------------------------------------------------------------

    def movers(self, rngs, active: np.ndarray, n: int) -> np.ndarray | None:
        """``(B, n)`` the agents that move this round (None: every agent of every swarm), drawn
        from each swarm's generator: ``n`` uniforms (``activation = p < 1``) or one integer
        (``"sequential"``) per active swarm, none for a swarm left out."""
        if self.activation == 1.0:
            return None
        out = np.zeros((len(rngs), n), dtype=bool)
        for b in np.flatnonzero(active).tolist():
            if self.activation == SEQUENTIAL:
                out[b, rngs[b].integers(n)] = True
            else:
                out[b] = rngs[b].random(n) < self.activation
        return out

    def measure(self, view, rngs, visibility: float, band) -> None:
        """Replace the true ranges of the visible pairs in ``view`` (a batch, one generator of
        ``rngs`` per row) by what each agent measures, and its ``farthest`` and ``radius`` by those
        of the measured ranges: the robust radius. In place; nothing without noise.

        The random models draw ``n * n`` standard normals per swarm from its generator (the
        diagonal's and the invisible pairs' are drawn too, so the count never depends on the
        configuration)."""
        if not self.noisy:
            return
        noise = np.zeros(view.ranges.shape)
        if self.random_noise:
            for row, rng in zip(noise, rngs, strict=True):
                rng.standard_normal(out=row)
        kernels.shield.measure_ranges(
            view.ranges,
            view.visible,
            noise,
            NOISE_MODELS.index(self.noise_model),
            self.range_noise,
            visibility,
            band.margin,
            self.sensor_margin * visibility,
            band.boundary_range(visibility),
            view.farthest,
            view.radius,
        )


def _activation(value: Any) -> float | str:
    if value == SEQUENTIAL:
        return SEQUENTIAL
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(
            f"activation must be a probability in (0, 1] or 'sequential', got {value!r}"
        )
    try:
        p = float(value)
    except OverflowError:  # an integer past a float's range
        p = math.inf
    if not 0.0 < p <= 1.0:
        raise ValueError(
            f"activation must lie in (0, 1] or be 'sequential', got {checks.shown(value)}"
        )
    return p


def loss_bound(kappa: float) -> float:
    """``1 - (1 - Phi(-kappa))^2``: the worst-case probability that an edge is lost in one round
    under Gaussian (or multiplicative) range noise with the robust radius of margin ``kappa``
    (module docstring)."""
    tail = 0.5 * math.erfc(kappa / math.sqrt(2.0))  # Phi(-kappa)
    return tail * (2.0 - tail)


IDEAL = Dynamics()
"""The paper's idealised model."""
