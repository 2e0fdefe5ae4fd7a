"""Registries: names, clear errors, and third-party methods and loaders through entry points."""

from __future__ import annotations

import sys
import textwrap

import pytest

from tralign import registry
from tralign.datasets import LOADERS
from tralign.errors import ConfigError
from tralign.methods import METHODS
from tralign.registry import PLUGIN_ERRORS, PLUGINS, Registry


def test_unknown_and_twice_registered_names_are_clear():
    reg: Registry[int] = Registry("widget")
    reg.register("a", 1)
    with pytest.raises(ConfigError, match="widget 'a' registered twice"):
        reg.register("a", 2)
    with pytest.raises(ConfigError, match=r"unknown widget 'b'; known: .*a"):
        reg.get("b")


PLUGIN = '''
import numpy as np
from tralign.types import Estimate


class ConstantAligner:
    """Always answers 7 px (a test plug-in)."""

    name = "plug-seven"
    color = False

    def prepare(self, img):
        return img

    def compare(self, map_prep, live_prep):
        return Estimate(shift=7.0)

    def align(self, map_img, live_img):
        return self.compare(map_img, live_img)

    def config(self):
        return {"class": "ConstantAligner"}


def detect(path):
    return (path / "PLUGIN_LAYOUT").is_file()


def load(path):
    raise NotImplementedError


LOADER = (detect, load)
'''


@pytest.fixture
def plugin_dist(tmp_path, monkeypatch):
    """A package installed on a temporary sys.path, with a dist-info declaring entry points."""
    (tmp_path / "tralign_test_plugin.py").write_text(textwrap.dedent(PLUGIN))
    info = tmp_path / "tralign_test_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: tralign-test-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[tralign.methods]\nplug-seven = tralign_test_plugin:ConstantAligner\nplug-broken = tralign_test_plugin_absent:Thing\n"
        "[tralign.loaders]\nplug-layout = tralign_test_plugin:LOADER\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    registry._entry_points.cache_clear()  # entry points are read once per process: read again with the plug-in
    yield
    registry._entry_points.cache_clear()
    for reg, name in ((METHODS, "plug-seven"), (LOADERS, "plug-layout")):
        reg._items.pop(name, None)
        reg._docs.pop(name, None)
    for store in (PLUGINS, PLUGIN_ERRORS):
        for key in [k for k in store if "plug-" in k]:
            del store[key]
    sys.modules.pop("tralign_test_plugin", None)


def test_entry_points_add_methods_and_loaders_and_a_broken_one_is_kept_apart(plugin_dist):
    from tralign.methods import make_method

    METHODS.load()
    LOADERS.load()
    METHODS.load_plugins()  # the built-ins were loaded before the plug-in was on sys.path
    LOADERS.load_plugins()
    assert "plug-seven" in METHODS and "plug-layout" in LOADERS
    assert make_method("plug-seven").align(None, None).shift == 7.0
    assert METHODS.doc("plug-seven").startswith("Always answers 7 px")
    assert PLUGINS["tralign.methods:plug-seven"] == "tralign_test_plugin:ConstantAligner"
    assert "ModuleNotFoundError" in PLUGIN_ERRORS["tralign.methods:plug-broken"]
    assert "sift" in METHODS  # the built-ins are untouched


def test_doctor_reports_plugins(plugin_dist):
    from tralign.cli.doctor import plugin_checks

    METHODS.load()
    LOADERS.load()
    METHODS.load_plugins()  # the built-ins were loaded before the plug-in was on sys.path
    checks = {c.name: c for c in plugin_checks()}
    assert checks["tralign.methods:plug-seven"].ok and not checks["tralign.methods:plug-broken"].ok


SLOW_BUILTIN = """
import time
from {package} import WIDGETS
time.sleep(0.05)  # a heavy import (torch, cv2) gives another thread time to look the name up
WIDGETS.register("slow", 1)
"""


def test_threads_that_look_up_at_once_wait_for_the_first_load(tmp_path, monkeypatch):
    # A program whose threads each called tralign.align(..., method="fuse") at start-up got
    # "unknown method 'fuse'; known: " in all but one: the registry was marked loaded before
    # its modules were imported, so the others saw it empty.
    import threading

    package = "tralign_test_widgets"
    (tmp_path / package).mkdir()
    (tmp_path / package / "__init__.py").write_text(
        f"from tralign.registry import Registry\nWIDGETS = Registry('widget', builtins={package!r})\n"
    )
    (tmp_path / package / "slow.py").write_text(SLOW_BUILTIN.format(package=package))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, package, raising=False)
    monkeypatch.delitem(sys.modules, f"{package}.slow", raising=False)
    import importlib

    widgets = importlib.import_module(package).WIDGETS
    found, errors = [], []

    def look_up() -> None:
        try:
            found.append(widgets.get("slow"))
        except ConfigError as err:
            errors.append(str(err))

    threads = [threading.Thread(target=look_up) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert errors == [] and found == [1, 1, 1, 1]
