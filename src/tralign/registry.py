"""Name -> item registries with "did you mean" errors, so that a new method, data-set loader or
transform is one file that calls ``register`` plus its test.

This module knows no concrete package. Each registry is declared where its items live and names
the package whose modules register the built-ins, and the entry-point group of the plug-ins:

.. code-block:: python

    METHODS = Registry("method", builtins="tralign.methods", plugins="tralign.methods")

Both are loaded on first use (``get``, ``names``, ``in``): every module (not subpackage) of the
``builtins`` package is imported, then the plug-ins. Other packages add methods and loaders
through entry points:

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
import functools
import importlib
import pkgutil
import threading
from collections.abc import Callable, Iterable
from typing import Any, Generic, TypeVar

from tralign.errors import ConfigError

T = TypeVar("T")

#: "group:name" -> why that plug-in could not be loaded
PLUGIN_ERRORS: dict[str, str] = {}
#: "group:name" -> the object path of each loaded plug-in
PLUGINS: dict[str, str] = {}


def close_names(name: object, known: Iterable[str]) -> list[str]:
    """Up to three of ``known`` that ``name`` may have meant, also where only the case differs:
    difflib compares characters as they are, so 'SIFT' got no suggestion ('Sift' did)."""
    known = list(known)
    close = difflib.get_close_matches(str(name), known, n=3, cutoff=0.6)
    if close:
        return close
    folded: dict[str, str] = {}
    for item in known:
        folded.setdefault(item.lower(), item)
    return [folded[m] for m in difflib.get_close_matches(str(name).lower(), folded, n=3, cutoff=0.6)]


def first_doc_line(obj: object) -> str:
    return ((getattr(obj, "__doc__", None) or "").strip().splitlines() or [""])[0]


class Registry(Generic[T]):
    """Names -> items of one kind.

    ``builtins``: the package whose modules register the built-in items when imported;
    ``plugins``: the entry-point group of other packages' items; ``coerce(name, obj)`` turns
    what is registered into an item (e.g. a bare factory into a method preset); ``describe(item)``
    is the item's one-line description when ``register`` is given none.
    """

    def __init__(
        self,
        kind: str,
        builtins: str | None = None,
        plugins: str | None = None,
        coerce: Callable[[str, Any], T] | None = None,
        describe: Callable[[T], str] = first_doc_line,
    ):
        self.kind = kind
        self.builtins = builtins
        self.plugins = plugins
        self._coerce = coerce
        self._describe = describe
        self._items: dict[str, T] = {}
        self._docs: dict[str, str] = {}
        self._loaded = False
        self._loading = False
        # Reentrant: a module imported by load() may use the registry (same thread, returns at
        # once); other threads wait for the load to end instead of seeing a half-filled registry.
        self._lock = threading.RLock()

    def register(self, name: str, item: Any = None, doc: str = "") -> Any:
        def add(obj: Any) -> Any:
            if name in self._items:
                raise ConfigError(f"{self.kind} {name!r} registered twice")
            value: T = self._coerce(name, obj) if self._coerce is not None else obj
            self._items[name] = value
            self._docs[name] = doc or self._describe(value)
            return obj

        return add(item) if item is not None else add

    def get(self, name: str) -> T:
        self.load()
        try:
            return self._items[name]
        except (KeyError, TypeError):  # TypeError: an unhashable name from a config file
            raise ConfigError(self._unknown_message(name)) from None

    def _unknown_message(self, name: object) -> str:
        close = close_names(name, self._items)
        if close:
            return f"unknown {self.kind} {name!r}; did you mean {' or '.join(close)}?"
        return f"unknown {self.kind} {name!r}; known: {', '.join(sorted(self._items))}"

    def names(self) -> list[str]:
        self.load()
        return sorted(self._items)

    def doc(self, name: str) -> str:
        return self._docs.get(name, "")

    def __contains__(self, name: str) -> bool:
        self.load()
        return name in self._items

    def load(self) -> None:
        """Import the built-in modules, then the plug-ins, once; each registers itself on import."""
        if self._loaded:
            return
        with self._lock:
            if self._loaded or self._loading:  # loading: a module that uses the registry while it is imported
                return
            self._loading = True
            try:
                if self.builtins is not None:
                    package = importlib.import_module(self.builtins)
                    for module in pkgutil.iter_modules(package.__path__):
                        if not module.ispkg and not module.name.startswith("_"):
                            importlib.import_module(f"{self.builtins}.{module.name}")
                if self.plugins is not None:
                    self.load_plugins()
            finally:
                # as before, a failed import is not retried on every lookup
                self._loading = False
                self._loaded = True

    def load_plugins(self) -> None:
        """Register the items of the installed packages' entry points (group ``plugins``)."""
        from types import ModuleType

        if self.plugins is None:
            return
        for entry in _entry_points().select(group=self.plugins):
            where = f"{self.plugins}:{entry.name}"
            try:
                item = entry.load()
                if not isinstance(item, ModuleType):  # a module registered its items on import
                    self.register(entry.name, item)
                PLUGINS[where] = entry.value
            except Exception as err:  # a broken third-party package must not break tralign
                PLUGIN_ERRORS[where] = f"{type(err).__name__}: {err}"


@functools.lru_cache(maxsize=1)
def _entry_points() -> Any:
    """Every installed package's entry points, read once: each read walks the metadata of every
    distribution in the environment (~40 ms here), and every registry asks for its group."""
    from importlib.metadata import entry_points

    return entry_points()
