"""Per-pair results of this checkout against another tralign (the base commit), method by method.

    python benchmarks/fuse_equivalence.py --base /work/main/.venv/bin/tralign --json docs/results/speed-equivalence.json

Runs ``tralign evaluate`` with each of the two installations (``--base``: the other one's
``tralign``; this one: the ``tralign`` beside this interpreter) on Michigan (all pairs) and
Stromovka, by day and under synthetic night (``--condition night --severity 0.9``), one
thread, and compares the Parquet results pair by pair: status, estimate and confidence equal
as floats (``identical``), else the largest difference and how many pairs changed between
failure and success (``|error| > 35 px`` or no estimate). ``--methods 'NEW~BASE;...'`` compares
this checkout's ``NEW`` with the base's ``BASE`` (``fuse:cascade=none~fuse``: the fusion
without the cascade, against the base's default). ``--base`` may be this checkout's own
``tralign`` (``fuse:xfeat_runtime=onnx~fuse``: one option against the default); ``--runs DIR``
keeps the run folders there instead of a temporary folder; with ``--recompare`` the rows of
``--json`` are compared again from those folders, nothing is run.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, finish, machine, table

DEFAULT_METHODS = [
    "grief-star-brief",
    "star-brief",
    "sift",
    "grief-xfeat:scale=0.5",
    "xfeat",
    "snn-xfeat",
    "kaze",
    "fuse:cascade=none,share_xfeat=false~fuse",
    "fuse:cascade=none~fuse",
]
FAIL_PX = 35.0


def evaluate(tralign: str, dataset: str, condition: str, method: str, out: Path) -> float:
    cmd = [tralign, "evaluate", str(DATA / dataset), "-m", method, "-o", str(out), "--threads", "1"]
    if condition == "night":
        cmd += ["--condition", "night", "--severity", "0.9"]
    start = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr[-3000:]}")
    return time.perf_counter() - start


def compare(new_run: Path, base_run: Path) -> dict[str, Any]:
    import numpy as np

    from tralign.evaluation.runner import load_results
    from tralign.evaluation.stats import failures

    cols = ["pair_id", "status", "estimate", "confidence", "abs_error"]
    new = load_results(new_run)[cols].sort_values("pair_id").reset_index(drop=True)
    base = load_results(base_run)[cols].sort_values("pair_id").reset_index(drop=True)
    if list(new["pair_id"]) != list(base["pair_id"]):
        raise SystemExit(f"{new_run} and {base_run} hold different pairs")

    def failed(frame: Any) -> Any:
        # every pair of both runs, an input error included: the two runs are compared pair by pair
        return failures(frame, FAIL_PX)

    est_new, est_base = new["estimate"].astype(float).to_numpy(), base["estimate"].astype(float).to_numpy()
    conf_new, conf_base = new["confidence"].astype(float).to_numpy(), base["confidence"].astype(float).to_numpy()
    same_est = (est_new == est_base) | (np.isnan(est_new) & np.isnan(est_base))
    same_conf = (conf_new == conf_base) | (np.isnan(conf_new) & np.isnan(conf_base))
    same = same_est & same_conf & (new["status"] == base["status"]).to_numpy()
    both = ~np.isnan(est_new) & ~np.isnan(est_base)
    moved = np.abs(est_new - est_base)[both]
    return {
        "pairs": len(new),
        "identical": int(same.sum()),
        "max_abs_estimate_diff_px": float(np.max(np.abs(est_new - est_base)[both])) if both.any() else 0.0,
        "max_abs_confidence_diff": float(np.nanmax(np.abs(conf_new - conf_base))) if both.any() else 0.0,
        "moved_over_0.001px": int((moved > 1e-3).sum()),
        "moved_over_0.01px": int((moved > 1e-2).sum()),
        "status_changes": int((new["status"] != base["status"]).sum()),
        "failure_changes": int((failed(new) != failed(base)).sum()),
        "fail_rate_new": float(failed(new).mean()),
        "fail_rate_base": float(failed(base).mean()),
        "max_estimate_diff_px": "",  # filled below, readable at any size
        "fail_pct_new": float(100 * failed(new).mean()),
        "fail_pct_base": float(100 * failed(base).mean()),
    }


def _readable(row: dict[str, Any]) -> None:
    for key, short in (("max_abs_estimate_diff_px", "max_estimate_diff_px"), ("max_abs_confidence_diff", "max_confidence_diff")):
        row[short] = f"{row[key]:.1e}" if row[key] else "0"


def recompare(json_path: Path, runs: Path) -> None:
    """The rows of an earlier run's JSON compared again from its kept run folders (new columns)."""
    data = json.loads(json_path.read_text())
    for row in data["rows"]:
        folder = runs / f"{row['dataset']}-{row['condition']}-{re.sub(r'[^A-Za-z0-9.=]+', '_', row['method'])}"
        row.update(compare(folder / "new", folder / "base"))
        _readable(row)
    json_path.write_text(json.dumps(data, indent=2, default=str) + "\n")
    print(table(data["rows"], [k for k in data["rows"][0] if not k.endswith("_s")]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="the other installation's tralign executable")
    parser.add_argument("--methods", default=";".join(DEFAULT_METHODS), help="NEW or NEW~BASE, separated by ';'")
    parser.add_argument("--datasets", default="michigan,stromovka")
    parser.add_argument("--conditions", default="day,night")
    parser.add_argument("--json")
    parser.add_argument("--append", action="store_true", help="keep the rows already in --json and run only the others")
    parser.add_argument("--runs", help="keep the run folders in this folder (default: a temporary one, removed)")
    parser.add_argument("--recompare", action="store_true", help="compare the rows of --json again from --runs; run nothing")
    args = parser.parse_args()
    if args.recompare:
        recompare(Path(args.json), Path(args.runs))
        return
    this = str(Path(sys.executable).parent / "tralign")
    started = machine()
    rows: list[dict[str, Any]] = []
    if args.append and args.json and Path(args.json).is_file():  # go on where an earlier run stopped
        rows = json.loads(Path(args.json).read_text())["rows"]
    done = {(r["dataset"], r["condition"], r["method"]) for r in rows}
    with tempfile.TemporaryDirectory() as scratch:
        tmp = args.runs or scratch
        for dataset in args.datasets.split(","):
            for condition in args.conditions.split(","):
                for entry in args.methods.split(";"):
                    new_spec, _, base_spec = entry.partition("~")
                    base_spec = base_spec or new_spec
                    if (dataset, condition, new_spec) in done:
                        continue
                    runs = Path(tmp) / f"{dataset}-{condition}-{re.sub(r'[^A-Za-z0-9.=]+', '_', new_spec)}"
                    base_s = evaluate(args.base, dataset, condition, base_spec, runs / "base")
                    new_s = evaluate(this, dataset, condition, new_spec, runs / "new")
                    row = {"dataset": dataset, "condition": condition, "method": new_spec, "base_method": base_spec}
                    row.update(compare(runs / "new", runs / "base"))
                    _readable(row)
                    row.update({"new_s": new_s, "base_s": base_s})
                    rows.append(row)
                    print(table([row], list(row)), flush=True)
                    finish("speed-equivalence", {"rows": rows, "base": args.base}, args.json, started)  # kept if stopped
    columns = ["dataset", "condition", "method", "base_method", "pairs", "identical", "max_abs_estimate_diff_px"]
    columns += ["max_abs_confidence_diff", "failure_changes", "fail_rate_new", "fail_rate_base"]
    print(table(rows, columns))
    finish("speed-equivalence", {"rows": rows, "base": args.base}, args.json, started)


if __name__ == "__main__":
    main()
