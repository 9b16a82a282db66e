"""PURE optimisers behind one interface: ``minimize(problem, rng, ...) -> OptimResult``."""

from __future__ import annotations

from collections.abc import Callable

from gcs_planner.planning.optimisers.base import IterationInfo, Optimiser, OptimResult, polish
from gcs_planner.planning.optimisers.ecm_pio import EcmPio
from gcs_planner.planning.optimisers.pio import ClassicPio

__all__ = [
    "ClassicPio",
    "EcmPio",
    "IterationInfo",
    "OptimResult",
    "Optimiser",
    "make",
    "polish",
    "register",
]

# Optimisers other than the paper's two, by name: benchmarks register their baselines here so the
# planner builds them exactly where it builds ECM-PIO (same problem, seeds, polish and budget).
_FACTORIES: dict[str, Callable[..., Optimiser]] = {}


def register(name: str, factory: Callable[..., Optimiser]) -> None:
    """Let ``make(name, **kwargs)`` build ``factory(**kwargs)`` (the planner's keyword parameters:
    pigeons, iterations, velocity limit, ...; a factory ignores what it does not use)."""
    if name in ("ecm-pio", "pio"):
        raise ValueError(f"{name!r} is built in")
    _FACTORIES[name] = factory


def make(name: str, **kwargs: object) -> Optimiser:
    """``"ecm-pio"``, ``"pio"`` or a registered name, with the planner's keyword parameters."""
    if name == "ecm-pio":
        return EcmPio(**kwargs)  # type: ignore[arg-type]
    if name == "pio":
        return ClassicPio(**kwargs)  # type: ignore[arg-type]
    if name in _FACTORIES:
        return _FACTORIES[name](**kwargs)
    known = ", ".join(["'ecm-pio'", "'pio'", *map(repr, sorted(_FACTORIES))])
    raise ValueError(f"unknown algorithm {name!r} (expected one of {known})")
