"""Alignment methods. Each file registers its presets in ``tralign.registry.METHODS``.

A method is named by a *spec*: ``NAME`` or ``NAME:key=value,key=value`` to override preset
parameters (``sift:n_features=1000,ratio=0.8``), optionally followed by modifiers joined
with ``+`` (``sift+sky``) that are looked up in ``MODIFIERS``. ``min_confidence=C`` is
accepted by every method: below that confidence it returns "no estimate" (``+abstain``).
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import Any

from tralign.errors import ConfigError
from tralign.methods.base import Aligner
from tralign.registry import METHODS, Registry

#: Wrappers that turn an aligner into another (``sift+sky``): ``modifier(aligner, **params)``.
MODIFIERS: Registry[Any] = Registry("method modifier")

for _module in pkgutil.iter_modules(__path__):
    if _module.name not in ("base", "features"):
        importlib.import_module(f"{__name__}.{_module.name}")


def parse_value(text: str) -> Any:
    low = text.strip().lower()
    if low in ("true", "yes"):
        return True
    if low in ("false", "no"):
        return False
    if low in ("none", "null"):
        return None
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text.strip()


def parse_params(text: str) -> dict[str, Any]:
    params: dict[str, Any] = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        if "=" not in item:
            raise ConfigError(f"parameter {item!r} is not key=value")
        key, value = item.split("=", 1)
        params[key.strip()] = parse_value(value)
    return params


def _split_part(part: str) -> tuple[str, dict[str, Any]]:
    name, _, params = part.partition(":")
    return name.strip(), parse_params(params)


def make_method(spec: str) -> Aligner:
    """Build an aligner from a spec such as ``sift``, ``grief-orb:n_features=800`` or ``sift+sky``."""
    parts = spec.split("+")
    name, params = _split_part(parts[0])
    # every method may abstain below a confidence (tralign.methods.fusion.AbstainingAligner)
    min_confidence = params.pop("min_confidence", None)
    try:
        aligner = METHODS.get(name)(**params)
    except TypeError as err:
        raise ConfigError(f"{name}: {err}") from None
    for part in parts[1:]:
        mod_name, mod_params = _split_part(part)
        try:
            aligner = MODIFIERS.get(mod_name)(aligner, **mod_params)
        except TypeError as err:
            raise ConfigError(f"+{mod_name}: {err}") from None
    if min_confidence is not None:
        aligner = MODIFIERS.get("abstain")(aligner, min_confidence=min_confidence)
    aligner.name = spec
    return aligner


__all__ = ["Aligner", "MODIFIERS", "make_method", "parse_params"]
