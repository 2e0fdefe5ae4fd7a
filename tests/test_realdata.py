"""Checks on the full annotated sets (TRALIGN_DATA, else ../shared/data, else where `tralign data get`
puts them); skipped without them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from http_helpers import file_server, mirror_of, write_manifest
from tralign.cli.main import app
from tralign.datasets import open_dataset
from tralign.evaluation.metrics import summarize
from tralign.evaluation.runner import evaluate, load_results

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.mark.slow  # evaluates real Michigan pairs
def test_ground_truth_sign_on_michigan(data_root, tmp_path):
    """SIFT agrees with gt = d_live - d_map; with the sign flipped the errors are large."""
    ds = open_dataset(data_root / "michigan", protocol="first-session")
    assert len(ds) == 55
    evaluate([ds], ["sift"], tmp_path / "run")
    frame = load_results(tmp_path / "run")
    ok = frame[frame["status"] == "ok"]
    right = np.median(np.abs(ok["estimate"] - ok["gt"]))
    wrong = np.median(np.abs(ok["estimate"] + ok["gt"]))
    assert right < 20 < 40 < wrong, (right, wrong)


def test_michigan_counts_match_the_grief_protocol(data_root):
    ds = open_dataset(data_root / "michigan", protocol="all-pairs")
    assert len(ds) == 330 and len({p.id for p in ds}) == 330
    assert [str(p) for p in ds.problems] == [
        f"{data_root / 'michigan' / 'ground_truth' / 'angles.txt'}:2: warning: 13 values, using the first 12"
    ]
    stromovka = open_dataset(data_root / "stromovka")
    assert len(stromovka) == 101 and not stromovka.problems


@pytest.fixture(scope="module")
def fetched_michigan(data_root, tmp_path_factory):
    """Michigan as a newcomer gets it: `tralign data get` from a mirror (here: of the JPEG copy,
    served on 127.0.0.1 with a manifest of its files), then grief-star-brief on all 330 pairs."""
    tmp = tmp_path_factory.mktemp("fetched")
    files = mirror_of(data_root / "michigan", "datasets/michigan")
    manifest = write_manifest(tmp / "mirror.tsv", "michigan", files)
    with file_server({"/" + path: data for path, data in files.items()}) as server:
        args = ["data", "get", "michigan", "--manifest", str(manifest), "--base-url", server.url, "--to", str(tmp / "data")]
        result = CliRunner().invoke(app, [*args, "--quiet"])
        assert result.exit_code == 0, result.output
        assert len(server.requests) == len(files)  # every file came over HTTP
    ds = open_dataset(tmp / "data" / "michigan", protocol="all-pairs")
    evaluate([ds], ["grief-star-brief"], tmp / "run")
    return summarize(load_results(tmp / "run"), threshold=35).iloc[0]


@pytest.mark.slow
def test_grief_star_brief_reproduces_the_published_michigan_failure_rate(fetched_michigan):
    """GRIEF (RAS 2016) reports 4.5 % for STAR/BRIEF at N = 1600 on Michigan; within 5 points."""
    assert fetched_michigan["n"] == 330
    assert abs(100 * fetched_michigan["fail_rate"] - 4.5) <= 5


@pytest.mark.slow
def test_data_fetched_by_data_get_reproduces_the_readmes_michigan_row(fetched_michigan):
    """The README's "Choose a method" row of grief-star-brief: Michigan fail % and median px, as printed."""
    header, row = None, None
    for line in README.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[0] == "method" and header is None:
            header = cells
        if cells[0] == "`grief-star-brief`":
            row = dict(zip(header, cells, strict=True))
            break
    assert row is not None, "no grief-star-brief row in the README"
    assert f"{100 * fetched_michigan['fail_rate']:.1f}" == row["Michigan fail % (>35 px)"]
    assert f"{fetched_michigan['median']:.1f}" == row["Michigan median px"]
