"""Robot backends behind one contract, chosen by name: ``sim``, ``aria``, ``replay``."""

from __future__ import annotations

import importlib
from typing import Any

from amigo_env.errors import NotAvailableError, UnknownBackendError
from backends.base import Backend

BACKENDS: dict[str, tuple[str, str | None]] = {
    "sim": ("backends.sim.backend:SimBackend", None),
    "aria": ("backends.aria.backend:AriaBackend", None),
    "replay": ("backends.replay:ReplayBackend", None),
}
"""Backend name -> (``module:Class``, the extra that provides its dependencies, if any)."""


def backend_class(name: str) -> type[Backend]:
    """The backend class registered as ``name``, imported on first use."""
    try:
        target, extra = BACKENDS[name]
    except KeyError:
        raise UnknownBackendError(
            f"unknown backend {name!r}; valid backends: {sorted(BACKENDS)}"
        ) from None
    module_name, class_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        if extra is None:
            raise
        raise NotAvailableError(f"the {name!r} backend", extra) from err
    cls: type[Backend] = getattr(module, class_name)
    return cls


def make_backend(name: str, **kwargs: Any) -> Backend:
    """Create the backend registered as ``name`` with its keyword options."""
    return backend_class(name)(**kwargs)


__all__ = ["BACKENDS", "Backend", "backend_class", "make_backend"]
