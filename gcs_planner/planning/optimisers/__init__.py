"""PURE optimisers behind one interface: ``minimize(problem, rng, ...) -> OptimResult``."""

from __future__ import annotations

from gcs_planner.planning.optimisers.base import IterationInfo, Optimiser, OptimResult, polish
from gcs_planner.planning.optimisers.ecm_pio import EcmPio
from gcs_planner.planning.optimisers.pio import ClassicPio

__all__ = ["ClassicPio", "EcmPio", "IterationInfo", "OptimResult", "Optimiser", "make", "polish"]


def make(name: str, **kwargs: object) -> Optimiser:
    """``"ecm-pio"`` or ``"pio"`` with keyword parameters of the respective class."""
    if name == "ecm-pio":
        return EcmPio(**kwargs)  # type: ignore[arg-type]
    if name == "pio":
        return ClassicPio(**kwargs)  # type: ignore[arg-type]
    raise ValueError(f"unknown algorithm {name!r} (expected 'ecm-pio' or 'pio')")
