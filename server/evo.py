"""Resolves the evolution functions the server calls (breeding, config, decoding) without importing engine."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

# Where each function lives in the real `evolution` package; the optional ones may be missing.
_REQUIRED = {
    "load_run_config": "evolution.config",
    "ConfigError": "evolution.config",
    "initial_population": "evolution.loop",
    "next_generation": "evolution.loop",
    "Individual": "evolution.population",
    "Evaluated": "evolution.population",
}
_OPTIONAL = {
    "phenotype_key": "evolution.decode",
    "decode": "evolution.decode",
    "decode_genome": "evolution.decode",
    "is_fragile": "evolution.evaluate",
}
# Imported only when a scene is asked for: evolution.tasks imports engine's (pure-Python) scene model.
SCENE_BUILDER = ("evolution.tasks", "build_scene")


class EvolutionUnavailable(RuntimeError):
    """The evolution package (or a required function of it) cannot be imported."""


@dataclass(frozen=True)
class EvolutionApi:
    """The evolution functions the orchestrator and API use; optional ones are None when absent."""

    load_run_config: Callable[[Any], Any]
    ConfigError: type[Exception]
    initial_population: Callable[[Any], list]
    next_generation: Callable[[Any, int, list, int], Any]
    Individual: type
    Evaluated: type
    phenotype_key: Callable[[Any, dict], str] | None = None
    decode: Callable[[Any, dict], Any] | None = None
    decode_genome: Callable[[Any, dict], Any] | None = None
    is_fragile: Callable[..., bool] | None = None
    scene_builder: tuple[str, str] | None = None

    def build_scene(self) -> Callable[..., Any] | None:
        """The task's scene builder, imported now (it brings engine's scene model); None when absent."""
        if self.scene_builder is None:
            return None
        try:
            return _lookup(*self.scene_builder, required=False)
        except ImportError:
            return None


def _lookup(module_name: str, attr: str, required: bool) -> Any:
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if required:
            raise EvolutionUnavailable(f"cannot import {module_name}: {exc}") from exc
        return None
    value = getattr(module, attr, None)
    if value is None and required:
        raise EvolutionUnavailable(f"{module_name} has no {attr}")
    return value


def load_evolution(name: str = "evolution") -> EvolutionApi:
    """Resolve the evolution functions.

    Args:
        name: "evolution" for the real package; any other module path names a single module that
            provides every function itself (tests and the queue benchmark use a tiny one).

    Returns:
        The resolved functions.

    Raises:
        EvolutionUnavailable: a required function is missing.
    """
    if name == "evolution":
        found = {attr: _lookup(mod, attr, True) for attr, mod in _REQUIRED.items()}
        found |= {attr: _lookup(mod, attr, False) for attr, mod in _OPTIONAL.items()}
        found["scene_builder"] = SCENE_BUILDER
    else:
        module = importlib.import_module(name)
        found = {attr: getattr(module, attr, None) for attr in (*_REQUIRED, *_OPTIONAL)}
        found["scene_builder"] = (name, "build_scene") if hasattr(module, "build_scene") else None
        missing = [attr for attr in _REQUIRED if found[attr] is None]
        if missing:
            raise EvolutionUnavailable(f"{name} lacks {', '.join(missing)}")
    return EvolutionApi(**found)
