"""The scripts outside the package (benchmarks/, scripts/, docs/): --help answers without doing the work, and missing
inputs give a clear message instead of a traceback."""

from __future__ import annotations

import importlib.util
import sys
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


# (script, its entry point, text that only its work prints)
ARGV_SCRIPTS = [
    ("benchmarks/fusion_tables.py", "main", "| method |"),
    ("benchmarks/heatmaps_speed.py", "main", "ms/image"),
    ("scripts/foundation_tables.py", "main", "| detector/descriptor |"),
    ("scripts/make_lock.py", "main", "# Exact pins of the environment"),
    ("docs/grief_results.py", "main", "## clean"),
    ("docs/heatmaps_eval.py", "cli", "| data set |"),
]


@pytest.mark.parametrize(("path", "entry", "work"), ARGV_SCRIPTS)
def test_scripts_answer_help_without_doing_their_work(path, entry, work, capsys):
    """These read sys.argv by hand: --help was a file name (a traceback), a run folder (an empty table) or ignored
    (make_lock.py printed the lock)."""
    with pytest.raises(SystemExit) as done:
        getattr(_load(REPO / path), entry)(["--help"])
    out = capsys.readouterr().out
    assert done.value.code == 0 and out.startswith("usage:") and work not in out


@pytest.mark.parametrize(
    ("path", "entry", "argv", "message"),
    [
        ("benchmarks/fusion_tables.py", "main", ["{missing}/fusion.json"], "no such file"),
        ("scripts/foundation_tables.py", "main", ["{missing}"], "make them with scripts/reproduce.sh"),
        ("docs/grief_results.py", "main", ["{missing}", "{missing}/out"], "missing run folder"),
        ("docs/heatmaps_eval.py", "cli", ["{missing}"], "missing run folder"),
        ("docs/heatmaps_eval.py", "cli", ["--sky", "{missing}"], "missing data folder"),
    ],
)
def test_scripts_name_what_is_missing(path, entry, argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as done:
        getattr(_load(REPO / path), entry)([a.format(missing=tmp_path / "none") for a in argv])
    assert done.value.code != 0 and message in f"{done.value.code}{capsys.readouterr().err}"


FAKE_BENCHMARK = """
import argparse, json, sys
def make_parser():
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json")
    for option in {options!r}:
        parser.add_argument(option)
    return parser
if __name__ == "__main__":
    make_parser().parse_args()
    with open({log!r}, "a") as log:
        log.write(json.dumps([{name!r}, sys.argv[1:]]) + "\\n")
"""


def test_bench_all_hands_each_script_only_the_options_it_takes(tmp_path, monkeypatch):
    """`tralign bench all --sizes ...` stopped bench_grief.py (which has no --sizes) before anything ran, and an
    option of grief's and parallel's alone (--repeat) stopped growth only after the other two had run."""
    import json

    from typer.testing import CliRunner

    from tralign.cli import bench
    from tralign.cli.main import app

    log = tmp_path / "log.jsonl"
    options = {"grief": ["--places", "--repeat"], "parallel": ["--repeat", "--method"], "growth": ["--sizes", "--method"]}
    for name, script in bench.BENCHMARKS.items():
        (tmp_path / script).write_text(FAKE_BENCHMARK.format(options=options[name], log=str(log), name=name))
    monkeypatch.setattr(bench, "benchmarks_dir", lambda: tmp_path)
    monkeypatch.setattr(sys, "argv", list(sys.argv))  # the command sets it for each script
    runner = CliRunner()
    args = ["bench", "all", "--quick", "--sizes", "10,20", "--repeat=2", "--method", "orb", "--places", "1"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    ran = dict(json.loads(line) for line in log.read_text().splitlines())
    assert ran == {
        "grief": ["--quick", "--repeat=2", "--places", "1"],
        "parallel": ["--quick", "--repeat=2", "--method", "orb"],
        "growth": ["--quick", "--sizes", "10,20", "--method", "orb"],
    }
    log.unlink()
    result = runner.invoke(app, ["bench", "all", "--sizes", "10", "--typo", "1"])
    assert "takes '--typo'" in str(result.exception) and not log.exists()  # refused before any ran
    result = runner.invoke(app, ["bench", "growth", "--sizes", "10"])  # one benchmark: everything to its script
    assert result.exit_code == 0 and json.loads(log.read_text()) == ["growth", ["--sizes", "10"]]


@pytest.mark.parametrize("script", ["bench_grief.py", "bench_parallel.py", "bench_growth.py"])
def test_speed_benchmarks_without_the_data_say_how_to_get_it(script, tmp_path, monkeypatch):
    """A fresh clone has no full data: bench_parallel.py printed its child's DataError traceback and
    bench_growth.py its child's ZeroDivisionError (no images to divide the pairs among)."""
    module = _load(REPO / "benchmarks" / script)
    monkeypatch.setattr(sys.modules["common"], "DATA", tmp_path)
    with pytest.raises(SystemExit) as done:
        module.main(["--quick"])
    assert f"missing data set {tmp_path / 'michigan'}: get it with `tralign data get michigan`" in str(done.value.code)


class _Instant:
    def align(self, map_img, live_img):
        return None


def test_run_py_records_the_machine_refuses_bad_options_first_and_has_a_quick_mode(tmp_path, monkeypatch):
    """benchmarks/run.py (`make bench`) wrote JSON without the machine or its load, had no quick mode (QUICK=1 still
    timed all 38 methods three times), and a mistyped method or --repeat 0 ended it with a traceback, the former
    only after every method before it had been timed."""
    import json

    run = _load(REPO / "benchmarks" / "run.py")
    made: list[str] = []
    real = run.make_method
    monkeypatch.setattr(run, "make_method", lambda spec: made.append(spec) or _Instant())
    out = tmp_path / "quick.json"
    record = run.main(["--quick", "--json", str(out)])
    assert made == run.QUICK_METHODS.split(",") and record["repeat"] == 1 and record["quick"] is True
    saved = json.loads(out.read_text())
    assert set(saved["median_ms_per_pair"]) == set(made) and saved["reference"] == "sift" and saved["pairs"] == 10
    assert saved["machine"]["cores"] and len(saved["machine"]["load_average"]) == 3
    assert len(saved["machine"]["load_average_after"]) == 3
    monkeypatch.setattr(run, "open_dataset", _no_work)
    monkeypatch.setattr(run, "make_method", real)
    for argv in (["--repeat", "0"], ["--methods", "ncc,no-such-method"]):
        with pytest.raises(SystemExit) as done:
            run.main(argv)
        assert done.value.code == 2


@pytest.mark.parametrize(
    ("script", "argv", "message"),
    [
        ("grid_headroom.py", ["michigan={missing}"], "missing run folder {missing}: make it with the commands in"),
        ("calibrated_select.py", ["michigan={missing}", "stromovka={missing}"], "missing run folder {missing}"),
        ("night_weights.py", ["michigan={missing}", "stromovka={missing}"], "missing run folder {missing}"),
        ("fallback_lodo.py", ["michigan={here},{missing}", "stromovka={here},{here}"], "missing run folder {missing}"),
        ("fallback_lodo.py", ["michigan={here}", "stromovka={here},{here}"], "expected 2 run folders after michigan="),
        ("night_evidence.py", ["michigan={here}"], "expected 3 run folders after michigan="),
        ("mimic_replicate.py", ["michigan"], "'michigan': expected NAME=FOLDER"),
        ("reblur_rule.py", ["michigan={missing}", "--out", "{here}/x"], "missing data set {missing}: get it with"),
        ("lighterglue_fuse.py", ["screen", "michigan={missing}", "stromovka={here}"], "missing run folder {missing}"),
        ("lighterglue_fuse.py", ["screen", "michigan={here}", "stromovka={here}"], "missing {here}/clean/members.pkl: make"),
        ("fourth_member.py", ["screen", "michigan={here}:{missing}", "stromovka={here}:{here}"], "missing run folder {missing}"),
        ("fourth_member.py", ["screen", "michigan={here}", "stromovka={here}:{here}"], "expected NAME=TODAYS_MEMBERS_FOLDER:"),
        (
            "fourth_member.py",
            ["screen", "michigan={here}:{here}", "stromovka={here}:{here}"],
            "missing {here}/clean/members.pkl: make",
        ),
        ("guided_member.py", ["screen", "michigan={here}:{missing}", "stromovka={here}:{here}"], "missing run folder {missing}"),
        ("guided_member.py", ["screen", "michigan={here}", "stromovka={here}:{here}"], "expected NAME=TODAYS_MEMBERS_FOLDER:"),
        (
            "guided_member.py",
            ["screen", "michigan={here}:{here}", "stromovka={here}:{here}"],
            "missing {here}/clean/members.pkl: make",
        ),
        ("arbiter_lodo.py", ["michigan={here},{missing}", "stromovka={here},{here}"], "missing run folder {missing}"),
        ("arbiter_lodo.py", ["michigan={here}", "stromovka={here},{here}"], "expected NAME=MEMBERS_FOLDER,EVALUATE_RUN"),
    ],
)
def test_screens_name_a_missing_run_folder_instead_of_a_traceback(script, argv, message, tmp_path, monkeypatch):
    """The issue-21 screens read run folders under /work/runs that a fresh clone lacks: they died with a
    FileNotFoundError, TralignError, ValueError (unpacking) or TypeError (too few runs) traceback."""
    paths = {"missing": tmp_path / "none", "here": tmp_path}
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))  # as running the script does: its folder on the path
    module = _load(REPO / "benchmarks" / script)
    monkeypatch.setattr(sys, "argv", [f"benchmarks/{script}", *(a.format(**paths) for a in argv)])
    with pytest.raises(SystemExit) as done:
        module.main()
    assert message.format(**paths) in str(done.value.code)


@pytest.mark.parametrize("script", ["scripts/reproduce.sh", "benchmarks/mimic_lodo.sh"])
def test_shell_scripts_answer_help_without_starting_their_runs(script, tmp_path):
    """Both ignored their arguments: `scripts/reproduce.sh --help` started the 30-60 min of runs that rewrite
    docs/results/*.json, `benchmarks/mimic_lodo.sh --help` the robustness grid runs."""
    import shutil
    import subprocess

    # A copy outside the repository, with no tralign on PATH: a script that ignores --help fails at once here.
    copy = tmp_path / script
    copy.parent.mkdir(parents=True)
    shutil.copy(REPO / script, copy)
    env = {"PATH": "/usr/bin:/bin"}
    done = subprocess.run(["bash", str(copy), "--help"], capture_output=True, text=True, env=env, timeout=30)
    assert done.returncode == 0 and "usage:" in done.stdout and not done.stderr
    done = subprocess.run(["bash", str(copy), "--bogus"], capture_output=True, text=True, env=env, timeout=30)
    assert done.returncode == 2 and "usage:" in done.stderr


def test_benchmark_failures_are_the_summary_s(tmp_path, monkeypatch):
    """benchmarks/common.run_failures counted a pair without ground truth as a success (|estimate - NaN| > t is
    False) and an input error as a failure; `tralign summary` scores neither."""
    from tralign.evaluation.rows import ResultRow
    from tralign.evaluation.store import RunStore
    from tralign.types import Estimate, ImageRef, Pair

    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    common = _load(REPO / "benchmarks" / "common.py")

    def row(pid: str, gt, estimate: Estimate | None) -> dict:
        pair = Pair(pid, ImageRef(Path(f"{pid}-m.png")), ImageRef(Path(f"{pid}-l.png")), gt_shift=gt)
        r = ResultRow.of("d", "m", pair)
        r = r.failed("error", "unreadable") if estimate is None else r.measured(estimate, 1.0, 1.0, 1.0)
        return r.record()

    RunStore(tmp_path).append(
        [
            row("right", 10.0, Estimate(shift=12.0)),
            row("zero", 0.0, Estimate(shift=0.0)),  # an exact 0 px answer, right
            row("wrong", 10.0, Estimate(shift=90.0)),
            row("none", 10.0, Estimate.none("no matches")),
            row("no-gt", None, Estimate(shift=500.0)),
            row("input-error", 10.0, None),
        ]
    )
    assert common.run_failures(tmp_path, "m") == {"right": False, "zero": False, "wrong": True, "none": True}


def test_lighterglue_fuse_rule_drops_by_day_prefers_r_on_a_tie_and_needs_fewer_night_failures(monkeypatch):
    """The rule committed before the screen (benchmarks/lighterglue_fuse.py): a variant that fails more by day on
    the tuning set is dropped, a night tie goes to R, and a pick must fail strictly fewer than fuse at night."""
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    lg = _load(REPO / "benchmarks" / "lighterglue_fuse.py")

    def counts(fuse, r, a):
        return {k: {"clean": c, "night-0.9": n} for k, (c, n) in zip(("fuse", "R", "A"), (fuse, r, a), strict=True)}

    assert lg.pick(counts((2, 12), (2, 10), (2, 10))) == "R"
    assert lg.pick(counts((2, 12), (2, 11), (2, 9))) == "A"
    assert lg.pick(counts((2, 12), (3, 5), (2, 11))) == "A"  # R dropped by day
    assert lg.pick(counts((2, 12), (2, 12), (3, 1))) is None  # R not strictly fewer, A dropped
    rows = [
        {"tuned_on": t, "reported_on": s, "condition": c, "pick": "R", "failures_fuse": 5, "failures_pick": f, "p_better": p}
        for t, s in (("michigan", "stromovka"), ("stromovka", "michigan"))
        for c, f, p in (("clean", 5, 1.0), ("night-0.9", 2 if t == "michigan" else 5, 0.03 if t == "michigan" else 1.0))
    ]
    assert lg.qualifies(rows)[0]
    rows[0]["failures_pick"] = 6  # worse by day on Stromovka
    assert not lg.qualifies(rows)[0]
    rows[0]["failures_pick"], rows[2]["pick"], rows[3]["pick"] = 5, "A", "A"
    assert "different variants" in lg.qualifies(rows)[1]


def test_fourth_member_rule_drops_by_day_breaks_a_tie_on_cost_and_needs_fewer_night_failures(monkeypatch):
    """The rule committed before the screen (benchmarks/fourth_member.py): a candidate that fails more by day on
    the tuning set is dropped, a night tie goes to the cheaper member, and a pick must fail strictly fewer than
    fuse at night."""
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    fm = _load(REPO / "benchmarks" / "fourth_member.py")
    assert fm.FOURTHS == ("grief-sift", "grief-surf", "grief-brisk", "grief-orb")

    def counts(fuse, sift, surf, brisk, orb):
        names = ("fuse", *fm.FOURTHS)
        return {k: {"clean": c, "night-0.9": n} for k, (c, n) in zip(names, (fuse, sift, surf, brisk, orb), strict=True)}

    cost = {"grief-sift": 400.0, "grief-surf": 450.0, "grief-brisk": 600.0, "grief-orb": 70.0}
    assert fm.pick(counts((2, 12), (2, 10), (2, 11), (2, 11), (2, 11)), cost) == "grief-sift"
    assert fm.pick(counts((2, 12), (2, 10), (2, 10), (2, 11), (2, 10)), cost) == "grief-orb"  # tie: the cheapest
    assert fm.pick(counts((2, 12), (2, 10), (1, 10), (2, 11), (3, 10)), cost) == "grief-sift"  # orb dropped by day
    assert fm.pick(counts((2, 12), (3, 1), (2, 12), (2, 13), (2, 12)), cost) is None  # none strictly fewer
    assert fm.pick(counts((2, 12), (3, 1), (3, 1), (3, 1), (3, 1)), cost) is None  # all dropped by day
    rows = [
        {
            "tuned_on": t,
            "reported_on": s,
            "condition": c,
            "pick": "grief-orb",
            "failures_fuse": 5,
            "failures_pick": f,
            "p_better": p,
        }
        for t, s in (("michigan", "stromovka"), ("stromovka", "michigan"))
        for c, f, p in (("clean", 5, 1.0), ("night-0.9", 2 if t == "michigan" else 5, 0.03 if t == "michigan" else 1.0))
    ]
    assert fm.qualifies(rows)[0]
    rows[3]["failures_pick"] = 6  # worse at night on Michigan
    assert not fm.qualifies(rows)[0]
    rows[3]["failures_pick"], rows[2]["pick"], rows[3]["pick"] = 5, "grief-sift", "grief-sift"
    assert not fm.qualifies(rows)[0]


def test_guided_member_keep_rule_needs_no_more_day_and_fewer_night_failures_on_both_sets(monkeypatch):
    """The keep rule committed before the screen (tralign.methods.xfeat_guided): on every set clean failures
    <= fuse's and night-0.9 failures strictly fewer."""
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    gm = _load(REPO / "benchmarks" / "guided_member.py")

    def counts(mich, strom):
        return {
            name: {"fuse": {"clean": f[0], "night-0.9": f[1]}, "A": {"clean": a[0], "night-0.9": a[1]}}
            for name, (f, a) in (("michigan", mich), ("stromovka", strom))
        }

    assert gm.keeps(counts(((2, 12), (2, 11)), ((7, 20), (7, 19))), "A")
    assert not gm.keeps(counts(((2, 12), (2, 12)), ((7, 20), (5, 19))), "A")  # a night tie on one set
    assert not gm.keeps(counts(((2, 12), (3, 1)), ((7, 20), (7, 19))), "A")  # worse by day on one set
    assert not gm.keeps(counts(((2, 12), (2, 11)), ((7, 20), (7, 21))), "A")  # worse at night on the other


def test_a_stored_evidence_only_estimate_still_sums_in_the_offline_fusion(monkeypatch):
    """The Siamese member's "no estimate" with its maximum at the end of its range is Estimate.evidence_only: fuse sums
    its curve all the same. night_members.compact dropped the flag and night_fusion.to_estimate made it a plain no
    estimate, so the offline fusion left the curve out (Stromovka glare 0.9: fuse -320 px, offline +42 px)."""
    import numpy as np

    from tralign.types import Estimate

    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    night_members = _load(REPO / "benchmarks" / "night_members.py")
    night_fusion = _load(REPO / "benchmarks" / "night_fusion.py")
    shifts = np.arange(-320.0, 321.0, 4.0)
    curve = (shifts, np.exp(-(((shifts + 320.0) / 30.0) ** 2)))
    real = Estimate.evidence_only("similarity peak at the end of the searched range", 0.4, info={"peak_curve": curve})
    stored = night_fusion.to_estimate(night_members.compact(real))
    assert stored.shift is None and stored.has_evidence and stored.evidence_confidence == pytest.approx(0.4)
    np.testing.assert_array_equal(stored.info["peak_curve"][1], curve[1])
    assert night_fusion.to_estimate(night_members.compact(Estimate.none("flat"))).has_evidence is False


def test_night_fusion_estimates_of_throw_away_rows_are_their_own(monkeypatch):
    """night_fusion.estimate_of cached by id(row): a row made and dropped in a loop got the id of the one
    before it, and with it that row's estimate."""
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    night_fusion = _load(REPO / "benchmarks" / "night_fusion.py")
    shifts = [night_fusion.estimate_of({"shift": float(s), "confidence": 1.0}).shift for s in range(50)]
    assert shifts == [float(s) for s in range(50)]


def _arbiter_module(monkeypatch):
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    return _load(REPO / "benchmarks" / "arbiter_lodo.py")


def test_arbiter_features_count_the_others_within_35_px_and_skip_candidates_without_an_estimate(monkeypatch):
    ar = _arbiter_module(monkeypatch)
    answers = {
        "fuse": (10.0, 0.5),
        "grief-star-brief": (40.0, None),  # 30 px from fuse, 35 px from ncc: both count
        "grief-xfeat:scale=0.5": (None, 0.9),  # no estimate: not selectable, near nothing
        "snn-xfeat": (-100.0, 0.2),
        "snn-xfeat:template=both": (-64.0, 0.3),
        "ncc": (75.0, 0.1),
    }
    feats = ar.features(answers)
    assert list(feats) == ["fuse", "grief-star-brief", "snn-xfeat", "snn-xfeat:template=both", "ncc"]
    onehot = slice(0, 6)
    assert feats["grief-star-brief"][onehot].tolist() == [0, 1, 0, 0, 0, 0]
    # confidence (None -> 0), others within 35 px, fuse's confidence
    assert feats["grief-star-brief"][6:].tolist() == [0.0, 2.0, 0.5]
    assert feats["fuse"][6:].tolist() == [0.5, 1.0, 0.5]
    assert feats["snn-xfeat"][6:].tolist() == [0.2, 0.0, 0.5]  # 36 px from template=both: beyond 35
    assert feats["ncc"][6:].tolist() == [0.1, 1.0, 0.5]


def test_arbiter_answers_the_most_probable_candidate_ties_go_to_fuse_then_member_order_none_without_estimates(monkeypatch):
    import numpy as np

    ar = _arbiter_module(monkeypatch)
    names = ar.CANDIDATES
    flat = ar.Arbiter(np.zeros(9), np.ones(9), np.zeros(9), 0.0)  # every candidate equally probable

    def answers(given):
        return {c: given.get(c, (None, None)) for c in names}

    all_there = answers({"fuse": (0.0, 0.1), "grief-star-brief": (100.0, 0.9), "ncc": (200.0, 0.8)})
    assert flat.choose(all_there) == "fuse"
    no_fuse = answers({"ncc": (50.0, 0.9), "grief-xfeat:scale=0.5": (5.0, 0.1)})
    assert flat.choose(no_fuse) == "grief-xfeat:scale=0.5"  # fuse has none: the first member with one
    assert flat.choose(answers({})) is None
    assert ar.arbiter_failed(flat, answers({}), gt=0.0)  # no estimate counts as a failure
    by_confidence = ar.Arbiter(np.zeros(9), np.ones(9), np.eye(9)[6], 0.0)
    assert by_confidence.choose(all_there) == "grief-star-brief"
    assert ar.arbiter_failed(by_confidence, all_there, gt=0.0)
    assert not ar.arbiter_failed(by_confidence, all_there, gt=110.0)


def test_arbiter_fit_learns_a_feature_that_marks_the_right_answer(monkeypatch):
    """A small set where only the right candidate is confident: the fitted weight of confidence is positive and
    the arbiter picks the right answer, though fuse is wrong on half the pairs."""
    import numpy as np

    ar = _arbiter_module(monkeypatch)
    rng = np.random.default_rng(0)
    pairs = []
    for i in range(40):
        gt = float(rng.uniform(-200, 200))
        right = ar.CANDIDATES[0 if i % 2 == 0 else 1 + i % 5]  # fuse on even pairs, another candidate on odd ones
        answers = {c: (gt + 100.0 + 50.0 * k, float(rng.uniform(0.0, 0.3))) for k, c in enumerate(ar.CANDIDATES)}
        answers[right] = (gt + 1.0, float(rng.uniform(0.7, 1.0)))
        pairs.append((answers, gt))
    arbiter = ar.Arbiter.fit(pairs)
    assert arbiter.coefficients()["standardised weights"]["confidence"] > 0
    assert not any(ar.arbiter_failed(arbiter, a, gt) for a, gt in pairs)
    assert sum(not ar.is_right(a["fuse"][0], gt) for a, gt in pairs) == 20


def test_arbiter_qualifies_only_with_no_worse_days_fewer_night_failures_on_both_sets_and_one_p_below_005(monkeypatch):
    ar = _arbiter_module(monkeypatch)

    def rows(strom, mich):
        """per set: (clean fuse, clean arbiter, night fuse, night arbiter, night p)"""
        out = []
        for name, (cf, ca, nf, na, p) in (("stromovka", strom), ("michigan", mich)):
            out.append({"reported_on": name, "condition": "clean", "failures_fuse": cf, "failures_arbiter": ca, "p_better": 1.0})
            out.append(
                {"reported_on": name, "condition": "night-0.9", "failures_fuse": nf, "failures_arbiter": na, "p_better": p}
            )
        return out

    assert ar.qualifies(rows((7, 7, 20, 12, 0.01), (2, 1, 12, 11, 0.5)))[0]
    assert not ar.qualifies(rows((7, 8, 20, 12, 0.01), (2, 1, 12, 11, 0.5)))[0]  # worse by day on one set
    ok, why = ar.qualifies(rows((7, 7, 20, 12, 0.01), (2, 2, 12, 12, 1.0)))
    assert not ok and "not fewer night failures on michigan" in why
    ok, why = ar.qualifies(rows((7, 7, 20, 18, 0.2), (2, 2, 12, 11, 0.5)))
    assert not ok and "p < 0.05" in why


def test_benchmark_failure_counts_a_non_finite_shift_as_no_estimate(monkeypatch):
    """The screens read ``est.shift`` straight from ``make_method(...).compare`` and counted ``s is None or |s - g| > t``:
    a NaN shift (a method's numeric accident) was a success there, a failure in ``tralign summary``."""
    import numpy as np

    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    common = _load(REPO / "benchmarks" / "common.py")
    for shift in (None, float("nan"), np.float32("nan"), float("inf"), -np.inf, "12"):
        assert common.no_estimate(shift) and common.is_failure(shift, 10.0) and common.error_or_inf(shift, 10.0) == np.inf
    assert not common.is_failure(np.float32(12.0), 10.0) and not common.is_failure(0, 0.0)
    assert common.is_failure(46.0, 10.0) and not common.is_failure(46.0, 10.0, threshold=40.0)
    assert common.error_or_inf(-3.0, 10.0) == 13.0
    for gt in (None, float("nan")):
        with pytest.raises(ValueError, match="without ground truth"):
            common.is_failure(12.0, gt)


def _stored(shift) -> dict:
    return {"p": {"shift": shift, "gt": 10.0}}


def _estimate(shift):
    from tralign.types import Estimate

    return Estimate(shift=shift)


@pytest.mark.parametrize(
    ("script", "score"),
    [
        ("night_members", lambda m, s: m.fail_rate(_stored(s)) == 100.0),
        ("reblur_members", lambda m, s: m.fail_rate(_stored(s)) == 100.0),
        ("cheap_fuse", lambda m, s: m.failed(_stored(s)) == {"p": True}),
        ("glare_lodo", lambda m, s: m.failed(_stored(s), None) == {"p": True}),
        ("reblur_lodo", lambda m, s: m.failed(_stored(s)) == {"p": True}),
        ("night_headroom", lambda m, s: m.wrong(_stored(s), ["p"]).tolist() == [True]),
        ("calibrated_select", lambda m, s: not m._right(_stored(s)["p"])),
        ("night_fusion", lambda m, s: m.fail({"p": (s, 10.0, 0.9)}) == 100.0),
        ("night_summary", lambda m, s: m.summary_row("d", "m", [s], [10.0], [1.0])["fail_rate"] == 1.0),
        ("fallback_lodo", lambda m, s: m.failed(s, 10.0)),
        ("fuse_cascade", lambda m, s: m.failed([s], 10.0)),
        ("witness_lodo", lambda m, s: m.failed(s, 10.0)),
        ("xfeat_inference", lambda m, s: m._fails(_estimate(s), 10.0)),
    ],
)
@pytest.mark.parametrize("shift", [float("nan"), float("inf")])
def test_benchmark_screens_score_a_non_finite_shift_as_a_failure(script, score, shift, monkeypatch):
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    assert score(_load(REPO / "benchmarks" / f"{script}.py"), shift)


def test_no_benchmark_scores_a_pair_its_own_way():
    """Every screen counts failures through common.is_failure / error_or_inf (or tralign's stats.failures): each of
    the ~20 copies of ``s is None or abs(s - g) > T`` had to be found and fixed one by one."""
    import re

    own_way = re.compile(r"is None or abs\(|abs\([^()]*(shift|est|answer|real)[^()]*\)\s*(>|<=)\s*(THRESHOLD|FAIL_PX|35)")
    found = [
        f"{path.name}:{number}: {line.strip()}"
        for path in sorted((REPO / "benchmarks").glob("*.py"))
        for number, line in enumerate(path.read_text().splitlines(), 1)
        if own_way.search(line)
    ]
    assert found == []


def test_sequence_views_chain_tralign_own_alignments_exactly(monkeypatch):
    """benchmarks/sequence_views.py: with x positions known for every image of three places, every chained view is the
    place's x_live - x_map exactly, and a missing alignment makes the view "no estimate", not a number."""
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    views_module = _load(REPO / "benchmarks" / "sequence_views.py")
    x_map, x_live = [0.0, 40.0, -25.0], [12.0, 70.0, 5.0]

    def align(a: float, b: float) -> float:
        return b - a  # x_b - x_a, the convention align(map=a, live=b) returns

    step = [
        {
            "M_k->M_k+1": align(x_map[k], x_map[k + 1]),
            "M_k+1->M_k": align(x_map[k + 1], x_map[k]),
            "L_k->L_k+1": align(x_live[k], x_live[k + 1]),
            "L_k+1->L_k": align(x_live[k + 1], x_live[k]),
            "M_k->L_k+1": align(x_map[k], x_live[k + 1]),
            "M_k+1->L_k": align(x_map[k + 1], x_live[k]),
        }
        for k in range(2)
    ]
    truth = [live - m for m, live in zip(x_map, x_live, strict=True)]
    a = {"gt": truth, "direct": list(truth), "step": step}
    middle = views_module.views(a, 1)
    assert set(middle) == {
        "direct",
        "map neighbour i-1",
        "map neighbour i+1",
        "live chain i-1",
        "live chain i+1",
        "live chain i-1, true neighbour",
        "live chain i+1, true neighbour",
    }
    assert all(value == pytest.approx(truth[1]) for value in middle.values())
    assert "map neighbour i-1" not in views_module.views(a, 0) and "live chain i+1" not in views_module.views(a, 2)
    a["direct"][0] = None  # the neighbour had no estimate: the chain through it has none either
    assert views_module.views(a, 1)["live chain i-1"] is None
    assert views_module.views(a, 1)["map neighbour i-1"] == pytest.approx(truth[1])


def test_sequence_views_vote_replaces_the_direct_answer_only_when_both_chains_agree_against_it(monkeypatch):
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    vote = _load(REPO / "benchmarks" / "sequence_views.py").vote
    assert vote({"direct": 100.0, "live chain i-1": 0.0, "live chain i+1": 10.0}) == 5.0
    assert vote({"direct": None, "live chain i-1": 0.0, "live chain i+1": 10.0}) == 5.0
    assert vote({"direct": 100.0, "live chain i-1": 0.0, "live chain i+1": 80.0}) == 100.0  # chains disagree
    assert vote({"direct": 30.0, "live chain i-1": 0.0, "live chain i+1": 10.0}) == 30.0  # one chain agrees with it
    assert vote({"direct": 100.0, "live chain i-1": 0.0}) == 100.0  # one chain only


def test_geometry_warps_keep_the_centre_and_move_the_rest_as_documented(monkeypatch):
    """benchmarks/geometry.py: a zoom about the centre keeps the centre column where it was and moves a column x px from
    it by (f - 1) x; a roll keeps the centre pixel and turns a horizontal line by the angle (counter-clockwise)."""
    import numpy as np

    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    geometry = _load(REPO / "benchmarks" / "geometry.py")
    img = np.zeros((101, 201), np.uint8)
    img[:, 100] = 255  # the centre column
    img[:, 150] = 255  # 50 px right of it
    zoomed = geometry.warped(img, "zoom", 1.1)
    columns = np.flatnonzero(zoomed[50] > 127)
    assert 100 in columns and 155 in columns and 150 not in columns
    line = np.zeros((101, 201), np.uint8)
    line[50, :] = 255
    rolled = geometry.warped(line, "roll", 10.0)
    assert rolled[50, 100] > 127  # the centre stays
    x = 150
    y = int(np.argmax(rolled[:, x]))  # counter-clockwise: right of the centre the line rises (smaller row)
    assert abs((50 - y) - 50 * np.tan(np.radians(10))) <= 1.5
    assert geometry.warped(img, "roll", 0.0) is img and geometry.warped(img, "zoom", 1.0) is img
    shifted = geometry.warped(img, "roll", geometry.RESAMPLED)  # the control: half a pixel right and down
    assert shifted[50, 100] < 255 and shifted[50, 101] > 0


def test_wrong_agreement_counts_only_pairs_both_members_get_wrong():
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        agreement = _load(REPO / "benchmarks" / "wrong_agreement.py").agreement
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    gt = {"p1": 0.0, "p2": 0.0, "p3": 0.0, "p4": 0.0}
    a = {"p1": 100.0, "p2": 100.0, "p3": 5.0, "p4": None}
    b = {"p1": 120.0, "p2": -200.0, "p3": 100.0, "p4": 90.0}
    rows = {k: {p: {"shift": v[p], "gt": gt[p]} for p in gt} for k, v in (("a", a), ("b", b))}
    counts = agreement(rows, "a", "b")
    # p1 and p2: both wrong and answered, p1 within 35 px; p3: a is right; p4: a has no estimate (wrong, not answered)
    assert counts["both wrong"] == 3 and counts["both answered"] == 2 and counts["agreeing (within 35 px)"] == 1
    assert 0 <= counts["chance share (shuffled)"] <= 1


def test_scale_search_bootstrap_is_zero_for_identical_answers_and_signed_for_fewer_failures():
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        scale_search = _load(REPO / "benchmarks" / "scale_search.py")
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    base = [True, False, True, False] * 5
    pairs = [f"p{i // 2}" for i in range(20)]
    assert scale_search._pair_bootstrap(base, base, pairs) == (0.0, 0.0)
    low, high = scale_search._pair_bootstrap(base, [False] * 20, pairs)
    assert low < 0 and high <= 0  # fewer failures: a negative difference in points
    assert scale_search.SCALES[1] == 1.0 and scale_search.SCALES[0] * scale_search.SCALES[2] == pytest.approx(1.0)
