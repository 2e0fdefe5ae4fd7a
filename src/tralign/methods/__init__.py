"""Alignment methods. Each module of this package registers its presets in :data:`METHODS`
(imported on the registry's first use); the engines behind them live in subpackages.

A method is named by a *spec*: ``NAME`` or ``NAME:key=value,key=value`` to override preset
parameters (``sift:n_features=1000,ratio=0.8``), optionally followed by modifiers joined
with ``+`` (``sift+sky``) that are looked up in ``MODIFIERS``. ``min_confidence=C`` is
accepted by every method: below that confidence it returns "no estimate" (``+abstain``).
"""

from __future__ import annotations

import inspect
import math
import threading
import types
import typing
from collections.abc import Callable
from typing import Any

from tralign.errors import ConfigError
from tralign.methods.base import Aligner
from tralign.methods.preset import Preset
from tralign.registry import Registry, close_names

#: Method name -> its :class:`~tralign.methods.preset.Preset`; other packages add theirs (or a bare aligner
#: factory) under the entry-point group ``tralign.methods``.
METHODS: Registry[Preset] = Registry(
    "method", builtins="tralign.methods", plugins="tralign.methods", coerce=Preset.of, describe=lambda preset: preset.doc
)
#: Wrappers that turn an aligner into another (``sift+sky``): ``modifier(aligner, **params)``.
MODIFIERS: Registry[Any] = Registry("method modifier", builtins="tralign.methods")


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
        key = key.strip()
        if not key:  # sift:=3 said "unknown parameter(s) ; known: ..."
            raise ConfigError(f"parameter {item!r} has no name (key=value)")
        if key in params:  # the last one silently won: sift:n_features=800,...,n_features=500 ran with 500
            raise ConfigError(f"parameter {key!r} is given twice in {text.strip()!r}")
        params[key] = parse_value(value)
    return params


def _split_part(part: str) -> tuple[str, dict[str, Any]]:
    name, _, params = part.partition(":")
    return name.strip(), parse_params(params)


_TYPE_WORDS = {bool: "true or false", int: "an integer", float: "a number", str: "text", type(None): "none"}


def coerce_param(method: str, key: str, value: Any, hint: Any) -> Any:
    """``value`` (as parsed from the spec) converted to the parameter's declared type, or a
    ConfigError naming the parameter: ``sift:n_features=abc`` must not reach the code as a string."""
    union = typing.get_origin(hint) in (typing.Union, types.UnionType)
    allowed = typing.get_args(hint) if union else (hint,)
    if not all(a in _TYPE_WORDS for a in allowed):
        return value  # Any, tuples, callables...: the method checks them itself
    if float in allowed and isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{method}: parameter {key} must be a finite number, not {value}")
    if type(value) in allowed:
        return value
    if bool in allowed and type(value) is int and value in (0, 1):
        return bool(value)
    if float in allowed and type(value) is int:
        try:
            return float(value)
        except OverflowError:  # an integer of 309+ digits: the OverflowError was a traceback
            raise ConfigError(
                f"{method}: parameter {key} must be a finite number, not an integer of {len(str(value))} digits"
            ) from None
    if int in allowed and type(value) is float and value.is_integer():
        return int(value)
    if str in allowed and value is not None:
        return str(value)
    wanted = " or ".join(_TYPE_WORDS[a] for a in allowed)
    raise ConfigError(f"{method}: parameter {key} must be {wanted}, not {value!r}")


def _coerced(name: str, preset: Preset, params: dict[str, Any]) -> dict[str, Any]:
    hints = preset.parameter_types()
    return {key: coerce_param(name, key, value, hints[key]) if key in hints else value for key, value in params.items()}


def modifier_types(modifier: Any) -> dict[str, Any]:
    """The declared type of each parameter of a modifier: its ``param_types`` (one that takes
    ``**params``), else its signature's annotations; without them ``+abstain:min_confidence=abc``
    reached ``float()`` as text and ``+selsearch:cache=maybe`` was the truthy string ``"maybe"``."""
    declared = getattr(modifier, "param_types", None)
    if declared is not None:
        return dict(declared)
    hints: dict[str, Any] = {}
    # one by one, not typing.get_type_hints: the wrapped aligner's annotation is often an import for type checking
    # only, which would leave every other parameter unconverted too
    for key, param in list(inspect.signature(modifier).parameters.items())[1:]:
        hint = param.annotation
        if isinstance(hint, str):
            try:
                hint = eval(hint, getattr(modifier, "__globals__", {}))  # the module's own annotation, as get_type_hints does
            except Exception:  # unresolvable: the value stays as parsed
                continue
        if hint is not inspect.Parameter.empty:
            hints[key] = hint
    return hints


def _named_parameters(factory: Any, skip: int = 0) -> list[str] | None:
    """The keyword parameters of ``factory`` after its first ``skip``, or None when it takes ``**kwargs``."""
    try:
        params = list(inspect.signature(factory).parameters.values())[skip:]
    except (TypeError, ValueError):
        return None
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return None
    return [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name != "self"]


def method_parameters(preset: Preset) -> list[str] | None:
    """The parameters a spec may give ``preset`` (its declared ``defaults``), or None where they cannot be told:
    a plug-in's bare factory that takes ``**kwargs``, whose ``defaults`` are only the named ones."""
    if preset.defaults is not None and preset.family != "plug-in":
        return list(preset.defaults)
    return _named_parameters(preset.build)


def modifier_parameters(modifier: Any) -> list[str] | None:
    """The parameters of a modifier (its ``param_types`` when it takes ``**params``), or None where unknown."""
    declared = getattr(modifier, "param_types", None)
    return list(declared) if declared is not None else _named_parameters(modifier, skip=1)


def check_parameters(owner: str, given: dict[str, Any], known: list[str], elsewhere: Callable[[], dict[str, list[str]]]) -> None:
    """A ConfigError for the names in ``given`` that ``owner`` does not take, with the names meant ("did you
    mean") or, for a parameter of another part of the spec (``elsewhere()``: owner -> its names), whose it is.
    Before, ncc, the Siamese and fusion methods and the modifiers said "__init__() got an unexpected keyword
    argument" without naming what they take, and the feature presets listed theirs without a suggestion."""
    unknown = [key for key in given if key not in known]
    if not unknown:
        return
    others = elsewhere()
    said, misplaced = [], False
    for key in unknown[:5]:
        close = close_names(key, known)
        owners = [name for name, names in others.items() if key in names]
        if close:
            said.append(f"{key} (did you mean {' or '.join(close)}?)")
        elif owners:
            said.append(f"{key} (a parameter of {', '.join(owners)})")
            misplaced = True
        else:
            said.append(key)
    more = f" and {len(unknown) - 5} more" if len(unknown) > 5 else ""
    where = (
        "; a method's parameters come before its modifiers (sift:n_features=800+flat), a modifier's after its name "
        "(sift+flat:window=0.2)"
        if misplaced
        else ""
    )
    plural = "s" if len(unknown) > 1 else ""
    raise ConfigError(f"{owner}: unknown parameter{plural} {', '.join(said)}{more}; known: {', '.join(known)}{where}")


def _modifiers_parameters() -> dict[str, list[str]]:
    return {f"+{name}": modifier_parameters(MODIFIERS.get(name)) or [] for name in MODIFIERS.names()}


#: More modifiers than any method needs; each wraps the one before, and 1,000 ``+abstain``
#: overflowed Python's stack in the code that walks the wrappers.
MAX_MODIFIERS = 16


def check_modifier_count(spec: str, count: int) -> None:
    if count > MAX_MODIFIERS:
        shown = spec if len(spec) <= 60 else spec[:57] + "..."
        raise ConfigError(f"method spec {shown!r} has {count} '+' modifiers; at most {MAX_MODIFIERS} are allowed")


def check_spec(spec: Any) -> None:
    """A ConfigError unless ``spec`` is text: ``load_method(None)`` (a config's missing key) ended in
    ``AttributeError: 'NoneType' object has no attribute 'split'``, and ``tralign.align(..., method=["sift"])``
    in ``TypeError: unhashable type: 'list'``."""
    if not isinstance(spec, str):
        raise ConfigError(f"a method spec is text such as 'star-brief' (see `tralign list`), not {spec!r}")


#: how deep specs may nest (``multi:inner=fuse:members=...``): a spec of 5000 nested ``multi:inner=``
#: built each inner method before checking it and ended in a RecursionError traceback
MAX_NESTING = 8
_nesting = threading.local()


def make_method(spec: str) -> Aligner:
    """Build an aligner from a spec such as ``sift``, ``grief-orb:n_features=800`` or ``sift+sky``.

    Parameter values are converted to the types the method declares (``n_features=1e3`` is
    the integer 1000); a value that does not fit is a ConfigError naming the parameter. Every
    ConfigError names the spec, so that with several ``-m`` the user knows which one is wrong.
    """
    check_spec(spec)
    depth = getattr(_nesting, "depth", 0)
    if depth >= MAX_NESTING:
        shown = spec if len(spec) <= 60 else spec[:57] + "..."
        raise ConfigError(f"method spec {shown!r} nests methods more than {MAX_NESTING} deep")
    _nesting.depth = depth + 1
    try:
        return _make_method(spec)
    except ConfigError as err:
        message = str(err)
        # a missing package (also an ImportError, which callers catch to skip) names its method already
        if isinstance(err, ImportError) or spec in message or message.startswith(spec.split(":", 1)[0].split("+", 1)[0]):
            raise
        # cut: a spec of a megabyte (nested multi:inner=...) was repeated whole in the message
        shown = spec if len(spec) <= 200 else spec[:197] + "..."
        raise ConfigError(f"{shown}: {message}") from err
    finally:
        _nesting.depth = depth


def _make_method(spec: str) -> Aligner:
    parts = spec.split("+")
    check_modifier_count(spec, len(parts) - 1)
    name, params = _split_part(parts[0])
    preset = METHODS.get(name)
    # snn and snn-slide import torch at their first image only: without torch they were built, `tralign doctor`
    # said "ok" and every image of an evaluation failed; the packages the preset declares are checked first
    preset.require_packages()
    # every method may abstain below a confidence (tralign.methods.fusion.AbstainingAligner)
    min_confidence = params.pop("min_confidence", None)
    if min_confidence is not None:
        min_confidence = coerce_param(name, "min_confidence", min_confidence, float)
    known = method_parameters(preset)
    if known is not None:  # min_confidence: every method's (above)
        check_parameters(name, params, [*known, "min_confidence"], _modifiers_parameters)
    params = _coerced(name, preset, params)
    try:
        aligner = preset.build(**params)
    except TypeError as err:
        raise ConfigError(f"{name}: {err}") from None
    for part in parts[1:]:
        mod_name, mod_params = _split_part(part)
        if getattr(aligner, "takes_views", False) and mod_name != "abstain":
            raise ConfigError(
                f"+{mod_name} cannot wrap {name}, whose comparison takes a place's views: put it on the inner method "
                f"({name}:inner=METHOD&{mod_name})"
            )
        modifier = MODIFIERS.get(mod_name)
        mod_known = modifier_parameters(modifier)
        if mod_known is not None:
            check_parameters(f"+{mod_name}", mod_params, mod_known, lambda: {name: [*(known or []), "min_confidence"]})
        hints = modifier_types(modifier)
        mod_params = {k: coerce_param(f"+{mod_name}", k, v, hints[k]) if k in hints else v for k, v in mod_params.items()}
        try:
            aligner = modifier(aligner, **mod_params)
        except TypeError as err:
            raise ConfigError(f"+{mod_name}: {err}") from None
    if min_confidence is not None:
        aligner = MODIFIERS.get("abstain")(aligner, min_confidence=min_confidence)
    aligner.name = spec
    return aligner


__all__ = ["METHODS", "MODIFIERS", "Aligner", "Preset", "make_method", "parse_params"]
