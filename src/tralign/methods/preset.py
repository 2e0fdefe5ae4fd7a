"""What the method registry holds: one :class:`Preset` per method name.

A preset says how to build its aligner and everything that can be said about the method
without building it: building may import torch, load weights or read comparison files, and
``tralign list`` must not. ``tralign doctor`` builds every preset to be sure it works.
"""

from __future__ import annotations

import importlib.util
import inspect
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from tralign.errors import ConfigError
from tralign.registry import first_doc_line


class MethodUnavailable(ConfigError, ImportError):
    """A package a method needs is missing here: a ConfigError (the command line says it in one line) that is
    also an ImportError (which callers catch to skip the method)."""


@dataclass(frozen=True)
class Preset:
    """A registered method.

    ``build(**overrides)`` makes a new aligner; ``defaults`` are the parameters a spec may
    override, with this preset's values (``None``: not declared, e.g. a plug-in's bare
    factory: ``tralign list`` then builds it to find out); ``param_types`` their declared types,
    used to convert spec values (``None``: read from ``build``'s signature). ``requires``: import
    names of optional packages it needs; ``check()`` raises, naming the fix, when it cannot be
    built here, without importing them. ``info()``: what ``tralign list`` shows beside the
    parameters (e.g. the training set of a shipped model). ``slow``: seconds per image on a CPU
    (its contract tests carry the ``slow`` mark: ``-m "not slow"`` leaves them out); ``shift_tolerance_px``: how far from a known
    synthetic shift the contract test accepts (a method whose curve is coarsely quantised may
    need more than 2 px); ``family``: the engine behind it.
    """

    name: str
    build: Callable[..., Any]
    doc: str = ""
    defaults: Mapping[str, Any] | None = None
    param_types: Mapping[str, Any] | None = None
    requires: tuple[str, ...] = ()
    check: Callable[[], None] | None = None
    info: Callable[[], dict[str, Any]] | None = None
    slow: bool = False
    shift_tolerance_px: float = 2.0
    family: str = ""

    @classmethod
    def of(cls, name: str, item: Any, **fields: Any) -> Preset:
        """``item`` itself when it is a Preset, else a preset of the bare factory ``item`` (an aligner
        class or function, e.g. a plug-in's), whose parameters are known from its signature only."""
        if isinstance(item, Preset):
            if item.name != name:
                raise ConfigError(f"preset {item.name!r} registered as {name!r}")
            return item
        return cls(
            name, item, **{"doc": first_doc_line(item), "defaults": signature_defaults(item), "family": "plug-in", **fields}
        )

    def parameter_types(self) -> dict[str, Any]:
        """The declared type of each parameter, where the code says it (coercion of spec values)."""
        if self.param_types is not None:
            return dict(self.param_types)
        return signature_types(self.build)

    def available(self) -> None:
        """Raise an ImportError (or the preset's own error) naming what is missing to build it here."""
        self.require_packages()
        if self.check is not None:
            self.check()

    def require_packages(self) -> None:
        """Raise :class:`MethodUnavailable` when a package of ``requires`` is missing. Unlike ``check()``, which
        may test the default parameters' needs (fuse's default members), this holds for any spec of the preset."""
        for module in self.requires:
            if importlib.util.find_spec(module) is None:
                err = MethodUnavailable(
                    f"{self.name} is unavailable here: No module named {module!r} (`tralign doctor` says what to install)"
                )
                err.name = module  # what `tralign doctor` and `tralign list` name the fix by
                raise err


def signature_types(factory: Callable[..., Any]) -> dict[str, Any]:
    """The annotated type of each parameter of ``factory`` (a class: of its ``__init__``); ``{}`` where the
    annotations cannot be resolved, so that the values stay as parsed."""
    annotated = factory.__init__ if inspect.isclass(factory) else factory
    try:
        hints = typing.get_type_hints(annotated)
    except Exception:  # unresolvable annotations: leave the values as parsed
        return {}
    hints.pop("return", None)
    return hints


def signature_defaults(factory: Callable[..., Any]) -> dict[str, Any] | None:
    """The keyword parameters of ``factory`` with their defaults (``None`` for a required one),
    or ``None`` when it takes ``**kwargs`` only, so its parameters cannot be told."""
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return None
    named = {
        n: (None if p.default is inspect.Parameter.empty else p.default)
        for n, p in params.items()
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and n != "self"
    }
    if not named and any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return None
    return named
