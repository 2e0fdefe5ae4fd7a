"""Data sets under synthetic conditions: relabelled pairs, unique ids, the CLI option."""

from __future__ import annotations

import numpy as np
import pytest

from tralign.datasets import open_dataset, sample_path
from tralign.datasets.conditions import apply_conditions, pair_seed, with_condition
from tralign.errors import ConfigError


def test_with_condition_relabels_and_is_deterministic() -> None:
    ds = open_dataset(sample_path())
    night = with_condition(ds, "night", seed=3)
    assert len(night) == len(ds)
    for old, new in zip(ds.pairs, night.pairs, strict=False):
        assert new.id == f"{old.id}@night"
        assert new.condition == "night(synthetic)"
        assert "synthetic" in new.tags and f"from:{old.condition}" in new.tags
        assert new.gt_shift == old.gt_shift
        assert new.map_image == old.map_image
        assert new.live_image.path == old.live_image.path and new.live_image.transforms
        assert new.live_image.seed == pair_seed(old.id, "night", 3)
        assert new.live_image.key != old.live_image.key
    first = night.pairs[0]
    np.testing.assert_array_equal(first.live_image.load(), with_condition(ds, "night", seed=3).pairs[0].live_image.load())
    assert not np.array_equal(first.live_image.load(), with_condition(ds, "night", seed=4).pairs[0].live_image.load())
    # Different pairs get different noise even when the seed argument is the same.
    assert len({p.live_image.seed for p in night.pairs}) == len(night)


def test_apply_conditions_keeps_ids_unique() -> None:
    ds = open_dataset(sample_path())
    merged = apply_conditions(ds, ["clean", "transition", "night", "night"])
    assert len(merged) == 3 * len(ds)
    assert len({p.id for p in merged}) == len(merged)
    assert {p.condition for p in merged} == {ds.pairs[0].condition, "transition(synthetic)", "night(synthetic)"}
    assert merged.name == ds.name
    heavy = with_condition(ds, "dusk", severity=0.9)
    assert heavy.pairs[0].id.endswith("@transition-s0.9")
    with pytest.raises(ConfigError, match="unknown condition"):
        with_condition(ds, "snowstorm")


def test_evaluate_cli_condition_option(tmp_path) -> None:
    from typer.testing import CliRunner

    from tralign.cli.main import app
    from tralign.evaluation.runner import load_results

    args = [
        "evaluate",
        str(sample_path()),
        "-m",
        "orb",
        "--condition",
        "clean",
        "--condition",
        "night",
        "-o",
        str(tmp_path / "run"),
        "-q",
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    res = load_results(tmp_path / "run")
    assert len(res) == 20 and res["pair_id"].is_unique
    night = res[res["condition"] == "night(synthetic)"]
    assert len(night) == 10 and night["pair_id"].str.endswith("@night").all()
    again = CliRunner().invoke(app, args)  # same command resumes: nothing left to do
    assert again.exit_code == 0 and "skipped 20" in again.output.replace("\n", " ")
