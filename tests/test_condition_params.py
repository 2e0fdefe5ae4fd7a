"""The parameters of each condition: the renderers use them, and the docs' table is theirs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tralign.cli.main import app
from tralign.errors import ConfigError
from tralign.images import condition_params as cp
from tralign.images import conditions

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    rng = np.random.default_rng(3)
    return rng.integers(0, 256, size=(48, 64, 3), dtype=np.uint8)


def test_the_docs_table_is_what_the_code_says():
    stored = json.loads((REPO / "docs" / "results" / "robustness-parameters.json").read_text())
    assert stored["rows"] == json.loads(json.dumps(cp.physical_table())), (
        "docs/results/robustness-parameters.json is stale: run "
        "tralign robustness parameters --json docs/results/robustness-parameters.json"
    )


def test_physical_values_follow_from_the_parameters():
    rows = {(r["condition"], r["quantity"]): r["values"] for r in cp.physical_table((0.3, 0.9))}
    assert rows[("motion-blur", "blur length")] == {"0.3": 12.0, "0.9": 30.0}
    assert rows[("jpeg", "JPEG quality")] == {"0.3": 44.0, "0.9": 10.0}
    night = cp.night_params(0.9)
    spot = rows[("night", "light in the torch's spot")]["0.9"]
    assert spot == pytest.approx(math.log2(night.exposure * (1 + night.ambient)), abs=1e-4)
    assert rows[("night", "white surface in the spot")]["0.9"] == pytest.approx(
        night.full_well * night.exposure * (1 + night.ambient), abs=1e-3
    )
    fog = cp.fog_params(0.3)
    assert rows[("fog", "transmission at the top row (far)")]["0.3"] == pytest.approx(100 * math.exp(-fog.beta), abs=1e-3)
    # more severe is darker, noisier, denser, longer
    for key in (
        ("night", "light in the torch's spot"),
        ("night", "SNR of white in the spot"),
        ("fog", "visibility (2 % contrast)"),
    ):
        assert rows[key]["0.9"] < rows[key]["0.3"], key


def test_renderers_use_their_parameter_functions(image, monkeypatch):
    """Changing a parameter function changes the pixels: the docs' numbers are the renderer's."""
    base = conditions.motion_blur(image, np.random.default_rng(0), severity=0.5)
    monkeypatch.setattr(conditions, "motion_blur_params", lambda s: cp.MotionBlurParams(length=1.0, max_angle=0.0))
    assert np.array_equal(conditions.motion_blur(image, np.random.default_rng(0), severity=0.5), image)
    assert not np.array_equal(base, image)
    explicit = conditions.jpeg(image, np.random.default_rng(0), quality=cp.jpeg_quality(0.9))
    assert np.array_equal(conditions.jpeg(image, np.random.default_rng(0), severity=0.9), explicit)
    for name, params in (("night_params", cp.night_params), ("fog_params", cp.fog_params), ("glare_params", cp.glare_params)):
        renderer = conditions.CONDITIONS[name.split("_")[0]]
        before = renderer(image, np.random.default_rng(0), severity=0.5)
        monkeypatch.setattr(conditions, name, lambda s, *a, params=params: params(1.0 if s < 1 else 0.0, *a))
        assert not np.array_equal(renderer(image, np.random.default_rng(0), severity=0.5), before), name


def test_transition_tint_is_the_renderers():
    p = cp.transition_params(0.6)
    assert p.tint() == pytest.approx((1 - 0.3, 1 - 0.06, 1 + 0.18))
    assert p.tint(0.0) == (1.0, 1.0, 1.0)


def test_cli_prints_and_writes_the_table(tmp_path):
    runner = CliRunner()
    shown = runner.invoke(app, ["robustness", "parameters", "--severity", "0.9"])
    assert shown.exit_code == 0 and "JPEG quality" in shown.output and "s=0.9: 10" in shown.output
    out = tmp_path / "p.json"
    assert runner.invoke(app, ["robustness", "parameters", "--json", str(out)]).exit_code == 0
    assert json.loads(out.read_text())["kind"] == "tralign-condition-parameters"


@pytest.mark.parametrize("severity", ["1.5", "-0.1", "nan"])
def test_a_severity_outside_the_renderers_range_is_refused(severity):
    """1.5 printed a JPEG quality of -22 (a table of renditions no renderer makes); nan a traceback."""
    with pytest.raises(ConfigError, match="severity must be in"):
        cp.physical_table((0.3, float(severity)))
    shown = CliRunner().invoke(app, ["robustness", "parameters", "--severity", severity])
    assert shown.exit_code == 2 and "--severity" in shown.output  # a usage error, not a traceback
    assert "JPEG quality" not in shown.output
