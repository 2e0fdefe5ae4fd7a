"""`tralign list`: fits 80 and 120 columns, whole parameters only, readable members, plain descriptions."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from tralign.cli.list_methods import distinct_descriptions, format_parameters, plain_doc
from tralign.cli.main import app

runner = CliRunner()


def test_plain_doc_drops_rst_markup():
    assert plain_doc("Slide the strip (``cv2.TM_CCOEFF_NORMED``), see :class:`~tralign.X` and `y`.") == (
        "Slide the strip (cv2.TM_CCOEFF_NORMED), see tralign.X and y."
    )


def test_parameters_are_whole_and_members_read_as_a_spec():
    config = {"class": "FusedAligner", "members": {"grief-star-brief": {"n": 1}, "snn-xfeat": {}}, "weights": [1.0, 1.0]}
    assert format_parameters(config) == "members=grief-star-brief|snn-xfeat, weights=1.0,1.0"
    long = {f"parameter_{i}": "value" for i in range(20)}
    text = format_parameters(long, limit=60)
    assert text.endswith("parameter_2=value +17 more") and text.startswith(
        "parameter_0=value, parameter_1=value, parameter_2=value"
    )
    assert format_parameters(long, limit=None).count("=value") == 20


def test_methods_that_share_a_description_get_what_tells_them_apart():
    configs = {"grief-sift": {"detector": "sift", "upright": False}, "grief-usift": {"detector": "sift", "upright": True}}
    docs = {"grief-sift": "SIFT/SIFT feature matching", "grief-usift": "SIFT/SIFT feature matching"}
    assert distinct_descriptions(docs, configs) == {
        "grief-sift": "SIFT/SIFT feature matching (upright=False)",
        "grief-usift": "SIFT/SIFT feature matching (upright=True)",
    }


BUILT: dict[str, object] = {}


@pytest.fixture
def built_once(monkeypatch):
    """Each method built once for both widths (building all of them is most of `tralign list`'s time)."""
    import tralign.methods

    # every method module imported first: one imported while the patch is on (fusion.py, by the registry's lazy
    # load) binds `make_method` to the cache for the rest of the session, and a later test's fuse was built from
    # members cached here (test_doctor's blocked onnxruntime then raised nothing)
    tralign.methods.METHODS.load()
    make = tralign.methods.make_method

    def cached(spec):
        if spec not in BUILT:
            try:
                BUILT[spec] = make(spec)
            except Exception as err:
                BUILT[spec] = err
        if isinstance(BUILT[spec], Exception):
            raise BUILT[spec]
        return BUILT[spec]

    monkeypatch.setattr(tralign.methods, "make_method", cached)


@pytest.mark.parametrize("width", [80, 120])
def test_list_fits_the_terminal_and_cuts_no_word(width, monkeypatch, built_once):
    monkeypatch.setenv("COLUMNS", str(width))
    out = runner.invoke(app, ["list"]).output
    lines = out.splitlines()
    assert max(map(len, lines)) <= width
    rows = [line.split("│") for line in lines if line.startswith("│")]
    names = [r[1].strip() for r in rows if r[1].strip()]
    assert {"grief-xfeat-lighterglue", "snn-xfeat-stromovka", "grief-usift", "ncc"} <= set(names)  # names never break
    assert "…" not in out  # nothing cut short: "+N more" says what is left out
    assert "``" not in out and "{'" not in out  # no RST markup, no raw dict
    assert (
        "members=grief-star-brief:reference_height=384|grief-xfeat:scale=0.5;reference_width=1024;reference_height=384|snn-xfeat:window_share=0.375"
        in "".join(r[3].strip() for r in rows)
    )
    descriptions = {}
    name = None
    for r in rows:
        name = r[1].strip() or name
        descriptions[name] = (descriptions.get(name, "") + " " + r[2].strip()).strip()
    assert descriptions["grief-sift"] != descriptions["grief-usift"]
    for modifier in ("sky", "abstain", "selsearch"):
        assert any(line.startswith(f"modifier +{modifier}: ") and len(line) > len(modifier) + 15 for line in lines)
