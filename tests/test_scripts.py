"""The scripts outside the package (benchmarks/, scripts/, docs/): --help answers without doing the work, and missing
inputs give a clear message instead of a traceback."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"tralign_script_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _no_work(*args, **kwargs):
    raise AssertionError("the script started its work")


@pytest.mark.parametrize(
    ("path", "work"),
    [("docs/figures/make_robustness_figures.py", "load"), ("docs/figures/make_conditions_grid.py", "sample_path")],
)
def test_figure_scripts_answer_help_and_refuse_unknown_options_without_replacing_the_figures(path, work, monkeypatch, capsys):
    module = _load(REPO / path)
    monkeypatch.setattr(module, work, _no_work)
    with pytest.raises(SystemExit) as done:
        module.main(["--help"])
    assert done.value.code == 0 and "--out" in capsys.readouterr().out
    with pytest.raises(SystemExit) as done:
        module.main(["--bogus"])
    assert done.value.code == 2 and "unrecognized arguments: --bogus" in capsys.readouterr().err
