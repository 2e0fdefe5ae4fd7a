"""Name -> factory registries, so that a new method, data-set loader or transform is one
file that calls ``register`` plus its test (image transforms: ``tralign.images.conditions.TRANSFORMS``).

Other packages add methods and loaders through entry points, found on first use:

.. code-block:: toml

    [project.entry-points."tralign.methods"]
    my-method = "my_package.aligners:MyAligner"      # a factory (class or function) -> Aligner
    [project.entry-points."tralign.loaders"]
    my-layout = "my_package.layout:LOADER"            # a (detect, load) pair

An entry point may also name a module that calls ``register`` itself when imported. A plug-in
that fails to import is left out and its error kept in ``PLUGIN_ERRORS`` (``tralign doctor``
shows it); it never stops the built-in methods from working.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable
from typing import Any, Generic, TypeVar

from tralign.errors import ConfigError

T = TypeVar("T")


class Registry(Generic[T]):
    def __init__(self, kind: str):
        self.kind = kind
        self._items: dict[str, T] = {}
        self._docs: dict[str, str] = {}

    def register(self, name: str, item: T | None = None, doc: str = "") -> Any:
        def add(obj: T) -> T:
            if name in self._items:
                raise ConfigError(f"{self.kind} {name!r} registered twice")
            self._items[name] = obj
            first_doc_line = ((getattr(obj, "__doc__", None) or "").strip().splitlines() or [""])[0]
            self._docs[name] = doc or first_doc_line
            return obj

        return add(item) if item is not None else add

    def get(self, name: str) -> T:
        _load_builtins()
        try:
            return self._items[name]
        except (KeyError, TypeError):  # TypeError: an unhashable name from a config file
            raise ConfigError(self._unknown_message(name)) from None

    def _unknown_message(self, name: object) -> str:
        close = difflib.get_close_matches(str(name), self._items, n=3, cutoff=0.6)
        if close:
            return f"unknown {self.kind} {name!r}; did you mean {' or '.join(close)}?"
        return f"unknown {self.kind} {name!r}; known: {', '.join(sorted(self._items))}"

    def names(self) -> list[str]:
        _load_builtins()
        return sorted(self._items)

    def doc(self, name: str) -> str:
        return self._docs.get(name, "")

    def __contains__(self, name: str) -> bool:
        _load_builtins()
        return name in self._items


METHODS: Registry[Callable[..., Any]] = Registry("method")
LOADERS: Registry[Any] = Registry("data-set loader")

#: entry-point group -> the registry it fills
PLUGIN_GROUPS = {"tralign.methods": METHODS, "tralign.loaders": LOADERS}
#: "group:name" -> why that plug-in could not be loaded
PLUGIN_ERRORS: dict[str, str] = {}
#: "group:name" -> the object path of each loaded plug-in
PLUGINS: dict[str, str] = {}

_loaded = False


def _load_builtins() -> None:
    """Import the built-in plug-in modules once; each registers itself on import."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    import tralign.datasets
    import tralign.methods  # noqa: F401

    _load_plugins()


def _load_plugins() -> None:
    from importlib.metadata import entry_points
    from types import ModuleType

    for group, registry in PLUGIN_GROUPS.items():
        for entry in entry_points(group=group):
            where = f"{group}:{entry.name}"
            try:
                item = entry.load()
                if not isinstance(item, ModuleType):  # a module registered its items on import
                    registry.register(entry.name, item)
                PLUGINS[where] = entry.value
            except Exception as err:  # a broken third-party package must not break tralign
                PLUGIN_ERRORS[where] = f"{type(err).__name__}: {err}"
