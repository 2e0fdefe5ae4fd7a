"""Pieces shared by several commands."""

from __future__ import annotations

import sys
from pathlib import Path

from rich.console import Console

from tralign.datasets import Dataset, open_dataset

console = Console(stderr=True)


def load_datasets(paths: list[Path], loader: str | None = None, **options: object) -> list[Dataset]:
    datasets = []
    for path in paths:
        ds = open_dataset(path, loader=loader, **options)
        for problem in ds.problems:
            console.print(f"[yellow]data problem:[/] {problem}", highlight=False)
        datasets.append(ds)
    names = [d.name for d in datasets]
    if len(set(names)) != len(names):
        # Two folders with the same name would share result keys: name them by path instead.
        for ds, path in zip(datasets, paths):
            ds.name = str(path)
    return datasets


def command_line() -> str:
    return " ".join(["tralign", *sys.argv[1:]])
