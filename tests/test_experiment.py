"""Experiment files: parsed with yaml.safe_load, errors with file and line, the same run as the flags."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tralign.cli.main import app
from tralign.datasets import open_dataset, sample_path
from tralign.datasets.public import data_root
from tralign.errors import ConfigError
from tralign.evaluation.experiment import Experiment
from tralign.evaluation.runner import load_results
from tralign.evaluation.store import RunStore

runner = CliRunner()
REPO = Path(__file__).resolve().parents[1]


def _write(tmp_path: Path, text: str, name: str = "exp.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_file_gives_the_same_experiment_as_the_flags(tmp_path):
    config = _write(
        tmp_path,
        f"out: {tmp_path / 'a'}\ndatasets:\n  - path: {sample_path()}\n    protocol: all-pairs\n"
        "methods: [ncc, phase-correlation]\nlimit: 4\n",
    )
    by_file = runner.invoke(app, ["evaluate", "--config", str(config), "-q"])
    by_flags = runner.invoke(
        app,
        [
            "evaluate",
            str(sample_path()),
            "--protocol",
            "all-pairs",
            "-m",
            "ncc",
            "-m",
            "phase-correlation",
            "--limit",
            "4",
            "-o",
            str(tmp_path / "b"),
            "-q",
        ],
    )
    assert by_file.exit_code == 0 and by_flags.exit_code == 0, by_file.output + by_flags.output
    a, b = (load_results(tmp_path / r).sort_values(["method", "pair_id"]).reset_index(drop=True) for r in "ab")
    assert len(a) == 8 and a[["method", "pair_id", "estimate"]].equals(b[["method", "pair_id", "estimate"]])
    recorded = [RunStore(tmp_path / r).read_meta()["invocations"][0]["experiment"] for r in "ab"]
    assert {k: v for k, v in recorded[0].items() if k != "out"} == {k: v for k, v in recorded[1].items() if k != "out"}
    assert recorded[0]["limit"] == 4 and recorded[0]["datasets"][0]["protocol"] == "all-pairs"


def test_the_run_folder_keeps_an_experiment_file_that_recreates_it(tmp_path):
    out = tmp_path / "run"
    for method in ("ncc", "phase-correlation"):
        result = runner.invoke(app, ["evaluate", str(sample_path()), "-m", method, "--limit", "2", "-o", str(out), "-q"])
        assert result.exit_code == 0, result.output
    saved = Experiment.from_file(out / "experiment.yaml")
    assert saved.methods == ["ncc", "phase-correlation"] and saved.out == out and saved.limit == 2
    result = runner.invoke(app, ["evaluate", "--config", str(out / "experiment.yaml"), "-q"])
    assert result.exit_code == 0 and "skipped 4 evaluations" in result.output.replace("\n", " ")


def test_the_experiment_file_keeps_the_data_sets_and_conditions_of_every_invocation(tmp_path):
    # a data set, then synthetic night on fewer pairs, added to a folder: experiment.yaml named only the
    # last invocation's data set, conditions and limit, so --config of it re-created a third of the folder
    mine = tmp_path / "mine"
    mine.mkdir()
    first = sorted((sample_path() / "season_00").glob("*.jpg"))[0]
    (mine / "a.jpg").write_bytes(first.read_bytes())
    (mine / "pairs.csv").write_text("map,live,gt\na.jpg,a.jpg,0\n")
    out = tmp_path / "run"
    for args in (
        [str(sample_path()), "--limit", "2"],
        [str(mine), "--limit", "2"],
        [str(sample_path()), "--condition", "night", "--limit", "1"],
    ):
        result = runner.invoke(app, ["evaluate", *args, "-m", "ncc", "-o", str(out), "-q"])
        assert result.exit_code == 0, result.output
    saved = Experiment.from_file(out / "experiment.yaml")
    assert [spec.path for spec in saved.datasets] == [sample_path(), mine]
    assert saved.conditions == ["clean", "night"] and saved.limit == 2
    result = runner.invoke(app, ["evaluate", "--config", str(out / "experiment.yaml"), "-q"])
    assert result.exit_code == 0 and "skipped 4 evaluations" in result.output.replace("\n", " ")


def test_an_experiment_round_trips_through_its_yaml(tmp_path):
    config = _write(
        tmp_path,
        "out: runs/x\ndatasets: [data/a, {path: data/b, loader: manifest}]\nmethods: sift\n"
        "conditions: night\nsample: 5\nseed: 3\n",
    )
    experiment = Experiment.from_file(config)
    assert experiment.methods == ["sift"] and experiment.conditions == ["night"] and experiment.datasets[1].loader == "manifest"
    again = Experiment.from_file(_write(tmp_path, experiment.to_yaml(), "again.yaml"))
    assert again == experiment


def test_unknown_key_is_named_with_its_line_and_a_suggestion(tmp_path):
    config = _write(tmp_path, "out: runs/x\nmethods: [sift]\ndatasets:\n  - path: data\n    protocl: all-pairs\n")
    with pytest.raises(ConfigError, match=r"exp.yaml:5: unknown key datasets.'protocl'; did you mean 'protocol'\?"):
        Experiment.from_file(config)
    with pytest.raises(ConfigError, match=r"exp.yaml:1: unknown key 'method'; did you mean 'methods'"):
        Experiment.from_file(_write(tmp_path, "method: [sift]\nout: x\ndatasets: [d]\n"))


def test_a_key_given_twice_is_named_with_its_lines(tmp_path):
    # YAML keeps the last value silently: the first methods list was never run
    with pytest.raises(ConfigError, match=r"exp.yaml:3: key 'methods' is given twice \(first on line 2\)"):
        Experiment.from_file(_write(tmp_path, "out: x\nmethods: [sift]\nmethods: [orb]\ndatasets: [d]\n"))
    with pytest.raises(ConfigError, match=r"exp.yaml:5: key 'datasets.protocol' is given twice \(first on line 4\)"):
        Experiment.from_file(
            _write(
                tmp_path,
                "out: x\nmethods: [sift]\ndatasets:\n  - {path: d, protocol: all-pairs,\n     protocol: first-session}\n",
            )
        )
    # the same key in two data sets is no repetition
    text = "out: x\nmethods: [sift]\ndatasets:\n  - {path: a, protocol: all-pairs}\n  - {path: b, protocol: all-pairs}\n"
    assert [d.protocol for d in Experiment.from_file(_write(tmp_path, text)).datasets] == ["all-pairs", "all-pairs"]


def test_bad_yaml_and_missing_keys_are_clear(tmp_path):
    with pytest.raises(ConfigError, match=r"exp.yaml:2: not valid YAML"):
        Experiment.from_file(_write(tmp_path, "out: x\nmethods: [sift]]\n"))
    with pytest.raises(ConfigError, match="'methods' is missing"):
        Experiment.from_file(_write(tmp_path, "out: x\ndatasets: [d]\n"))
    with pytest.raises(ConfigError, match="limit must be a whole number"):
        Experiment.from_file(_write(tmp_path, "out: x\ndatasets: [d]\nmethods: [sift]\nlimit: 0\n"))
    with pytest.raises(ConfigError, match="cannot read"):
        Experiment.from_file(tmp_path / "absent.yaml")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        # `out: [a]` ran into a folder named "['a']", and YAML 1.1 reads 010 as 8: the run went to folder 8
        ("out: [a]\ndatasets: [d]\nmethods: [ncc]\n", r"exp.yaml:1: out must be a path written as text, not \['a'\]"),
        ("datasets: [d]\nmethods: [ncc]\nout: 010\n", r"exp.yaml:3: out must be a path written as text, not 8 \(YAML"),
        (
            "out: x\nmethods: [ncc]\ndatasets:\n  - path: [1, 2]\n",
            r"exp.yaml:3: data set 1's path must be a path written as text, not \[1, 2\]",
        ),
        ("out: x\nmethods: [ncc]\ndatasets: [{path: true}]\n", r"data set 1's path must be a path written as text, not True"),
        # `methods: [null]` was "unknown method 'None'", a mapping "parameter '1}' is not key=value", without the file
        (
            "out: x\ndatasets: [d]\nmethods: [ncc, 5]\n",
            r"exp.yaml:3: methods entry 2 must be a method spec written as text, not 5",
        ),
        ("out: x\ndatasets: [d]\nmethods: [null]\n", r"exp.yaml:3: methods entry 1 must be a method spec .*, not None"),
        ("out: x\ndatasets: [d]\nmethods: [{ncc: 1}]\n", r"methods entry 1 must be a method spec .*, not \{'ncc': 1\}"),
        ("out: x\ndatasets: [d]\nmethods: [[ncc]]\n", r"methods entry 1 must be a method spec .*, not \['ncc'\]"),
    ],
)
def test_paths_and_method_specs_must_be_written_as_text(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        Experiment.from_file(_write(tmp_path, text))


def test_a_bad_method_spec_in_a_file_names_the_file(tmp_path):
    # `tralign run a.yaml b.yaml` said "unknown method 'ncx'" without saying which file had it
    good = _write(tmp_path, f"out: {tmp_path / 'good'}\ndatasets: [{sample_path()}]\nmethods: [ncc]\n", "good.yaml")
    typo = _write(tmp_path, f"out: {tmp_path / 'typo'}\ndatasets: [{sample_path()}]\nmethods: [ncc, 'ncc:x=1']\n", "typo.yaml")
    for args in (
        ["run", str(good), str(typo), "--check"],
        ["evaluate", "--config", str(typo)],
        ["robustness", "run", "--config", str(typo)],
    ):
        result = runner.invoke(app, args)
        assert result.exit_code != 0 and str(result.exception).startswith(f"{typo}: "), (args, str(result.exception))
        assert "unknown parameter x" in str(result.exception)  # the method's own message follows
    assert not (tmp_path / "typo").exists()


def test_data_paths_expand_environment_variables(tmp_path, monkeypatch):
    monkeypatch.setenv("TRALIGN_DATA", "/somewhere")
    experiment = Experiment.from_file(_write(tmp_path, "out: $HOME/r\ndatasets: ['${TRALIGN_DATA}/michigan']\nmethods: [sift]\n"))
    assert experiment.datasets[0].path == Path("/somewhere/michigan") and "$" not in str(experiment.out)
    monkeypatch.delenv("TRALIGN_DATA")
    # unset: where the tests look (../shared/data if it exists, else where `tralign data get` puts the sets)
    assert Experiment.from_file(tmp_path / "exp.yaml").datasets[0].path == data_root() / "michigan"
    monkeypatch.chdir(tmp_path)  # no ../shared/data here
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    if sys.platform == "linux":
        assert Experiment.from_file(tmp_path / "exp.yaml").datasets[0].path == tmp_path / "xdg" / "tralign" / "michigan"
    with pytest.raises(ConfigError, match="environment variable NOPE_NOT_SET is not set"):
        Experiment.from_file(_write(tmp_path, "out: x\ndatasets: [$NOPE_NOT_SET/m]\nmethods: [sift]\n"))


def test_limit_and_sample_pick_a_few_pairs():
    ds = open_dataset(sample_path())
    base = Experiment(datasets=[], methods=[], out=Path("x"))
    assert [p.id for p in base.with_overrides(limit=3).subset(ds).pairs] == [p.id for p in ds.pairs[:3]]
    first = [p.id for p in base.with_overrides(sample=4, seed=1).subset(ds).pairs]
    assert len(first) == 4 and first == [p.id for p in base.with_overrides(sample=4, seed=1).subset(ds).pairs]
    assert first != [p.id for p in base.with_overrides(sample=4, seed=2).subset(ds).pairs]
    assert base.with_overrides(limit=3).with_overrides(sample=2).limit is None  # the later option wins


def test_a_bad_method_fails_before_any_data_set_is_read(tmp_path):
    result = runner.invoke(
        app, ["evaluate", str(tmp_path / "no-such-data"), "-m", "ncc", "-m", "nosuch", "-o", str(tmp_path / "r")]
    )
    assert result.exit_code != 0 and "unknown method 'nosuch'" in str(result.exception)


def test_choices_are_refused_by_the_parser(tmp_path):
    for args in (
        ["nav", str(tmp_path), "--format", "xml"],
        ["evaluate", str(sample_path()), "-m", "ncc", "-o", "x", "--loader", "bogus"],
        ["evaluate", str(sample_path()), "-m", "ncc", "-o", "x", "--condition", "snow"],
        ["summary", str(tmp_path), "--by", "nope"],
    ):
        result = runner.invoke(app, args)
        assert result.exit_code == 2 and "Invalid value" in result.output, args
    from typing import get_args

    from tralign.cli.common import LoaderName
    from tralign.datasets import LOADERS

    assert (
        set(get_args(LoaderName))
        == set(LOADERS.names())
        >= {"bearnav", "consolidated", "grief-places", "grief-seasons", "known-shift", "manifest"}
    )


def test_config_and_data_set_flags_do_not_mix(tmp_path):
    config = _write(tmp_path, f"out: {tmp_path / 'a'}\ndatasets: [{sample_path()}]\nmethods: [ncc]\n")
    result = runner.invoke(app, ["evaluate", "--config", str(config), "-m", "sift"])
    assert result.exit_code != 0 and "not both" in str(result.exception)


def test_run_checks_every_file_first_then_goes_on_after_a_failed_one(tmp_path):
    good = _write(tmp_path, f"out: {tmp_path / 'good'}\ndatasets: [{sample_path()}]\nmethods: [ncc]\nlimit: 2\n", "good.yaml")
    typo = _write(tmp_path, f"out: {tmp_path / 'typo'}\ndatasets: [{sample_path()}]\nmethods: [ncx]\n", "typo.yaml")
    result = runner.invoke(app, ["run", str(good), str(typo)])
    assert result.exit_code != 0 and "unknown method 'ncx'" in str(result.exception)
    assert not (tmp_path / "good").exists()  # nothing ran
    clash = _write(
        tmp_path,
        f"out: {tmp_path / 'good'}\ndatasets: [{{path: {sample_path()}, protocol: all-pairs}}]\nmethods: [ncc]\n",
        "clash.yaml",
    )
    result = runner.invoke(app, ["run", str(good), str(clash), str(good), "-q"])
    assert result.exit_code == 1 and "1 of 3 experiment(s) failed" in result.output and "already in run folder" in result.output
    assert len(load_results(tmp_path / "good")) == 2


@pytest.mark.parametrize("command", ["evaluate", "run"])
def test_each_method_is_built_once_per_run(tmp_path, monkeypatch, command):
    import tralign.evaluation.runner as runner_module
    import tralign.methods as methods

    built = []
    original = methods.make_method

    def counting(spec, *args, **kwargs):
        built.append(spec)
        return original(spec, *args, **kwargs)

    monkeypatch.setattr(methods, "make_method", counting)
    monkeypatch.setattr(runner_module, "make_method", counting)
    config = _write(
        tmp_path, f"out: {tmp_path / 'run'}\ndatasets: [{sample_path()}]\nmethods: [ncc, phase-correlation]\nlimit: 2\n"
    )
    args = ["evaluate", "--config", str(config), "-q"] if command == "evaluate" else ["run", str(config), "-q"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert sorted(built) == ["ncc", "phase-correlation"] and len(load_results(tmp_path / "run")) == 4


def test_shipped_experiment_files_are_valid():
    files = sorted((REPO / "experiments").glob("*.yaml"))
    assert files
    for path in files:
        experiment = Experiment.from_file(path)
        experiment.build_methods()
        assert str(experiment.out).startswith("runs/"), path
        json.dumps(experiment.to_dict())


def test_condition_and_grid_errors_name_the_file_and_run_check_finds_them(tmp_path):
    # `conditions: [nigth]` passed `tralign run --check` and failed only when its data set loaded (after
    # the files before it had run), as `unknown condition 'nigth'` without the file; a grid's bad
    # severity did not name the file either
    base = f"out: {tmp_path / 'r'}\ndatasets: [{sample_path()}]\nmethods: [ncc]\n"
    for extra, message in (
        ("conditions: [nigth]\n", r"typo.yaml: unknown condition 'nigth'"),
        ("conditions: [clean, nigth]\nseverities: [0.3]\n", r"typo.yaml: unknown condition 'nigth'"),
        ("severities: [0, 0.5]\n", r"typo.yaml: a robustness severity must be in \(0, 1\]"),
        ("severities: [0.3, 0.3]\n", r"typo.yaml: a severity is given twice"),
    ):
        config = _write(tmp_path, base + extra, "typo.yaml")
        with pytest.raises(ConfigError, match=message):
            Experiment.from_file(config)
        result = runner.invoke(app, ["run", str(config), "--check"])
        assert result.exit_code != 0 and "typo.yaml" in str(result.exception), extra
    assert Experiment.from_file(_write(tmp_path, base + "conditions: [none, dusk, blur]\n", "ok.yaml")).conditions


@pytest.mark.parametrize(
    ("command", "flags"),
    [
        (["evaluate"], ["--condition-seed", "7"]),
        (["evaluate"], ["--severity", "0.9"]),
        (["robustness", "run"], ["--condition-seed", "7"]),
    ],
)
def test_condition_flags_beside_a_file_are_refused_not_ignored(tmp_path, command, flags):
    # they were silently dropped: the renditions were those of the file's seed and severity
    config = _write(tmp_path, f"out: {tmp_path / 'a'}\ndatasets: [{sample_path()}]\nmethods: [ncc]\nconditions: [jpeg]\n")
    result = runner.invoke(app, [*command, "--config", str(config), *flags, "--limit", "1", "-q"])
    assert result.exit_code != 0 and "not both" in str(result.exception)
    assert not (tmp_path / "a").exists()


def _twelve_bit_set(tmp_path: Path, shift: int = 23) -> Path:
    """A manifest of one pair of 16-bit PNGs from a 12-bit camera, x_live - x_map == shift."""
    import cv2

    from conftest import shifted_pair, textured_image, twelve_bit

    map_img, live_img = shifted_pair(shift, width=512, base=textured_image(800, 192))
    folder = tmp_path / "cam12"
    folder.mkdir()
    assert cv2.imwrite(str(folder / "m.png"), twelve_bit(map_img))
    assert cv2.imwrite(str(folder / "l.png"), twelve_bit(live_img, seed=1))
    (folder / "pairs.csv").write_text(f"map,live,gt\nm.png,l.png,{shift}\n")
    return folder


def test_image_bits_in_a_file_and_on_the_command_line(tmp_path):
    data = _twelve_bit_set(tmp_path)
    config = _write(tmp_path, f"out: {tmp_path / 'a'}\ndatasets:\n  - path: {data}\n    image_bits: 12\nmethods: [ncc]\n")
    experiment = Experiment.from_file(config)
    assert experiment.load()[0].pairs[0].live_image.bits == 12
    assert experiment.to_dict()["datasets"][0]["image_bits"] == 12
    plain = Experiment.from_file(_write(tmp_path, f"out: {tmp_path / 'b'}\ndatasets: [{data}]\nmethods: [ncc]\n", "b.yaml"))
    assert "image_bits" not in plain.to_dict()["datasets"][0]  # the default stays out of meta.json
    bad = _write(tmp_path, f"out: {tmp_path / 'c'}\ndatasets:\n  - path: {data}\n    image_bits: 8\nmethods: [ncc]\n", "c.yaml")
    with pytest.raises(ConfigError, match=r"c\.yaml: datasets\.image_bits must be a whole number of significant bits"):
        Experiment.from_file(bad)
    result = runner.invoke(app, ["evaluate", "--config", str(config), "--image-bits", "12"])
    assert result.exit_code != 0 and "not both" in str(result.exception)


def test_evaluate_with_image_bits_sees_the_camera_and_a_resume_with_other_bits_is_refused(tmp_path):
    data, out = _twelve_bit_set(tmp_path), tmp_path / "run"
    result = runner.invoke(app, ["evaluate", str(data), "-m", "star-brief", "--image-bits", "12", "-o", str(out), "-q"])
    assert result.exit_code == 0, result.output
    row = load_results(out).iloc[0]
    assert row["status"] == "ok" and abs(row["estimate"] - 23) < 2  # x_live - x_map of the camera's frames
    # the same folder read with the top byte is other pixels: refused, not mixed with the 12-bit results
    again = runner.invoke(app, ["evaluate", str(data), "-m", "star-brief", "-o", str(out), "-q"])
    assert again.exit_code != 0 and "already in run folder" in str(again.exception) and "image_bits=12" in str(again.exception)
    assert load_results(out).iloc[0]["estimate"] == row["estimate"]
