"""A small network that restores night images before every member sees them, trained on one set, reported on the other (issue 21).

Classical denoisers lost at night (docs/night.md: the night noise is blotchy — shot noise blurred
by 1.4 px — so a filter tuned to white noise has nothing to remove), and a coarser XFeat scale
helped one set and hurt the other. Here a small U-Net learns the inverse of the night renderer
itself from the tuning set's own images: input the grey night rendition, target the grey clean
image, both at half resolution; its output, enlarged back, replaces the live image of a pair
whose *dark share* (the fraction of grey pixels at 0-2 grey levels) is at least ``theta``, for
every member of ``fuse``. Map images and clean live images stay as they are (the gate).

The protocol, written and committed before any network was trained (seen before: the members'
and ``fuse``'s failures by day and at night 0.9 on both sets, docs/results/night-headroom.json):

* training set: every image of the tuning set (Michigan: its 60; Stromovka: its 202), each rendered
  at night K times (Michigan K = 8, Stromovka K = 3: ~500-600 renditions either way) with severity
  drawn uniformly from [0.6, 1.0] and seeds 10,000 + i (the evaluation's renditions use the
  data set's own per-pair seeds), alternately rendered on the colour image (then made grey) and on
  the grey image (a grey member gets the condition rendered on grey: one channel's shot noise);
  grey, reduced by 2 (area averaging);
* network: U-Net, 1 -> 12 -> 24 -> 48 channels (two 3x3 convolutions + ReLU per level, max-pool
  down, bilinear up, skip connections), sigmoid output; L1 loss on random 96 x 96 crops, batch 8,
  Adam 1e-3, 2,000 steps, torch seed 0, two threads;
* gate: ``theta`` = the midpoint between the largest dark share among the tuning set's clean images
  and the smallest among its night-0.9 live images (rendered on grey and on colour), rounded to two
  decimals;
* candidate: ``fuse`` with every gated image replaced by the network's output (grey, repeated
  into three channels for a colour member); measured on the other set at night 0.9 against
  today's ``fuse`` (failures, fixed / broken, one-sided exact McNemar), and the gate counted on
  every clean image of the other set (a gated clean image would have to be run too);
* it becomes a default candidate only if, in both directions, its night failures are not higher
  than ``fuse``'s and no clean image is gated (or the gated ones change no answer), and at least
  one direction has p < 0.05; only then would it be built as a modifier and the grid re-run.

    python benchmarks/night_denoise.py train ../shared/data/michigan --protocol all-pairs --k 8 \
        --out /work/runs/nightnet/michigan.pt
    python benchmarks/night_denoise.py train ../shared/data/stromovka --k 3 --out /work/runs/nightnet/stromovka.pt
    python benchmarks/night_denoise.py members ../shared/data/stromovka --model /work/runs/nightnet/michigan.pt \
        --out /work/runs/nightnet/michigan-on-stromovka
    python benchmarks/night_denoise.py members ../shared/data/michigan --protocol all-pairs \
        --model /work/runs/nightnet/stromovka.pt --out /work/runs/nightnet/stromovka-on-michigan
    python benchmarks/night_denoise.py screen michigan=/work/runs/cheapfuse/mem-mich stromovka=/work/runs/cheapfuse/mem-strom \
        --json docs/results/night-denoise.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "2")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

CROP, BATCH, STEPS, LR = 96, 8, 2000, 1e-3
SEVERITY = (0.6, 1.0)
SEED_BASE = 10_000


def dark_share(gray: np.ndarray) -> float:
    return float(np.mean(gray <= 2))


def _half(gray: np.ndarray) -> np.ndarray:
    import cv2

    h, w = gray.shape
    return cv2.resize(gray, (w // 2, h // 2), interpolation=cv2.INTER_AREA)


def _gray(img: np.ndarray) -> np.ndarray:
    from tralign.images import to_gray

    return to_gray(img) if img.ndim == 3 else img


def unet() -> Any:
    import torch
    from torch import nn

    def block(a: int, b: int) -> nn.Module:
        return nn.Sequential(
            nn.Conv2d(a, b, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(b, b, 3, padding=1), nn.ReLU(inplace=True)
        )

    class UNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.e1, self.e2, self.e3 = block(1, 12), block(12, 24), block(24, 48)
            self.d2, self.d1 = block(48 + 24, 24), block(24 + 12, 12)
            self.out = nn.Conv2d(12, 1, 1)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            f = nn.functional
            a = self.e1(x)
            b = self.e2(f.max_pool2d(a, 2))
            c = self.e3(f.max_pool2d(b, 2))
            up = f.interpolate(c, size=b.shape[-2:], mode="bilinear", align_corners=False)
            d = self.d2(torch.cat([up, b], 1))
            up = f.interpolate(d, size=a.shape[-2:], mode="bilinear", align_corners=False)
            return torch.sigmoid(self.out(self.d1(torch.cat([up, a], 1))))

    return UNet()


def all_images(dataset: Any) -> list[Any]:
    refs = {}
    for p in dataset.pairs:
        for ref in (p.map_image, p.live_image):
            refs.setdefault(ref.key, ref)
    return list(refs.values())


def train(args: argparse.Namespace) -> None:
    import torch

    from tralign.datasets import open_dataset
    from tralign.images.conditions import night

    torch.set_num_threads(2)
    torch.manual_seed(0)
    ds = open_dataset(args.dataset, **({"protocol": args.protocol} if args.protocol else {}))
    refs = all_images(ds)
    pick = np.random.default_rng(0)
    inputs, targets = [], []
    start = time.time()
    for i, ref in enumerate(refs):
        colour = ref.load(color=True)
        clean = _half(_gray(colour)).astype(np.float32) / 255
        for k in range(args.k):
            rng = np.random.default_rng(SEED_BASE + i * args.k + k)
            source = colour if k % 2 == 0 else _gray(colour)
            dark = night(source, rng, float(pick.uniform(*SEVERITY)))
            inputs.append(_half(_gray(dark)).astype(np.float32) / 255)
            targets.append(clean)
    print(f"{len(refs)} images, {len(inputs)} renditions in {time.time() - start:.0f} s", flush=True)
    net = unet()
    opt = torch.optim.Adam(net.parameters(), lr=LR)
    h, w = inputs[0].shape
    start = time.time()
    for step in range(STEPS):
        idx = pick.integers(0, len(inputs), BATCH)
        ys, xs = pick.integers(0, h - CROP + 1, BATCH), pick.integers(0, w - CROP + 1, BATCH)
        x = np.stack([inputs[j][y : y + CROP, c : c + CROP] for j, y, c in zip(idx, ys, xs, strict=True)])[:, None]
        t = np.stack([targets[j][y : y + CROP, c : c + CROP] for j, y, c in zip(idx, ys, xs, strict=True)])[:, None]
        loss = torch.nn.functional.l1_loss(net(torch.from_numpy(x)), torch.from_numpy(t))
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 200 == 0 or step == STEPS - 1:
            print(f"step {step:5d} L1 {float(loss):.4f} ({time.time() - start:.0f} s)", flush=True)
    theta = gate_threshold(ds)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"state": net.state_dict(), "theta": theta, "trained_on": str(args.dataset), "k": args.k}, args.out)
    print(f"theta {theta}; saved {args.out}")


def gate_threshold(ds: Any) -> float:
    """Midpoint between the largest clean dark share and the smallest night-0.9 live dark share, 2 decimals."""
    from tralign.datasets.conditions import with_condition

    clean = max(dark_share(_gray(ref.load(color=False))) for ref in all_images(ds))
    dark_ds = with_condition(ds, "night", severity=0.9)
    night_min = min(dark_share(_gray(p.live_image.load(color=c))) for p in dark_ds.pairs for c in (False, True))
    print(f"largest clean dark share {clean:.4f}, smallest night-0.9 live dark share {night_min:.4f}")
    return round((clean + night_min) / 2, 2)


class Restorer:
    """The trained network applied to an image whose dark share passes the gate."""

    def __init__(self, path: Path):
        import torch

        saved = torch.load(path, weights_only=False)
        self.net = unet()
        self.net.load_state_dict(saved["state"])
        self.net.eval()
        self.theta = float(saved["theta"])
        self.gated = 0

    def __call__(self, img: np.ndarray) -> np.ndarray:
        import cv2
        import torch

        gray = _gray(img)
        if dark_share(gray) < self.theta:
            return img
        self.gated += 1
        half = _half(gray).astype(np.float32) / 255
        with torch.inference_mode():
            out = self.net(torch.from_numpy(half)[None, None])[0, 0].numpy()
        h, w = gray.shape
        full = np.clip(cv2.resize(out, (w, h), interpolation=cv2.INTER_LINEAR) * 255 + 0.5, 0, 255).astype(np.uint8)
        return cv2.cvtColor(full, cv2.COLOR_GRAY2BGR) if img.ndim == 3 else full


def members(args: argparse.Namespace) -> None:
    import torch
    from cheap_fuse import _store, xfeat_pair_rows
    from night_members import Images, run_one

    from tralign.datasets import open_dataset
    from tralign.datasets.conditions import with_condition
    from tralign.evaluation.executors import set_up_evaluation_process

    set_up_evaluation_process(1)
    torch.set_num_threads(1)
    restore = Restorer(args.model)

    class Restored(Images):
        def get(self, ref: Any, color: bool) -> np.ndarray:
            key = (ref.key, color)
            if key not in self.store:
                img = restore(ref.load(color=color))
                img.setflags(write=False)
                self.store[key] = img
            return self.store[key]

    base = open_dataset(args.dataset, **({"protocol": args.protocol} if args.protocol else {}))
    clean_gated = sum(dark_share(_gray(ref.load(color=c))) >= restore.theta for ref in all_images(base) for c in (False, True))
    ds = with_condition(base, "night", severity=0.9)
    pairs = [p for p in ds.pairs if p.gt_shift is not None]
    folder = args.out / "night-0.9"
    folder.mkdir(parents=True, exist_ok=True)
    images = Restored()
    start = time.time()
    _store(folder / "star-n1600.pkl", run_one("grief-star-brief", pairs, None, images)["rows"], time.time() - start)
    start = time.time()
    xfeat_rows, snn_rows = xfeat_pair_rows(0.5, 1600, pairs, images)
    _store(folder / "xfeat-s0.5-n1600.pkl", xfeat_rows, time.time() - start)
    _store(folder / "snn-xfeat-s0.5.pkl", snn_rows, time.time() - start)
    meta = {"theta": restore.theta, "clean_images_gated": int(clean_gated), "images_restored": restore.gated}
    (args.out / "meta.json").write_text(json.dumps(meta) + "\n")
    print(meta)


def _screen_row(head: dict, method: str, plain: dict[str, bool], restored: dict[str, bool], gate: dict) -> dict:
    from multiscale_fuse import paired

    base, other, fixed, broken, p = paired(plain, restored)
    return {
        **head,
        "method": method,
        "n": len(base),
        "failures_plain": int(sum(base)),
        "failures_restored": int(sum(other)),
        "fixed": fixed,
        "broken": broken,
        "p_better": p,
        **gate,
    }


def screen(args: argparse.Namespace) -> None:
    from cheap_fuse import failed, load
    from common import finish, machine, named_folders
    from multiscale_fuse import fused_failures
    from night_headroom import MEMBERS

    started = machine()
    roots = named_folders(args.sets)
    rows = []
    for tune, report in (("michigan", "stromovka"), ("stromovka", "michigan")):
        restored = args.runs / f"{tune}-on-{report}"
        meta = json.loads((restored / "meta.json").read_text())

        head = {"trained_on": tune, "reported_on": report}
        gate = {"theta": meta["theta"], "clean_images_gated": meta["clean_images_gated"]}
        today, new = fused_failures(Path(roots[report]) / "night-0.9", None), fused_failures(restored / "night-0.9", None)
        rows.append(_screen_row(head, "fuse", today, new, gate))
        for spec, key in MEMBERS.items():
            plain, mine = load(Path(roots[report]) / "night-0.9" / f"{key}.pkl"), load(restored / "night-0.9" / f"{key}.pkl")
            rows.append(_screen_row(head, spec, failed(plain), failed(mine), gate))
    for row in rows:
        print(row)
    finish("night-denoise", {"rows": rows}, args.json, started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("dataset")
    t.add_argument("--protocol")
    t.add_argument("--k", type=int, required=True)
    t.add_argument("--out", type=Path, required=True)
    m = sub.add_parser("members")
    m.add_argument("dataset")
    m.add_argument("--protocol")
    m.add_argument("--model", type=Path, required=True)
    m.add_argument("--out", type=Path, required=True)
    s = sub.add_parser("screen")
    s.add_argument("sets", nargs=2)
    s.add_argument("--runs", type=Path, default=Path("/work/runs/nightnet"))
    s.add_argument("--json")
    args = parser.parse_args()
    {"train": train, "members": members, "screen": screen}[args.cmd](args)


if __name__ == "__main__":
    main()
