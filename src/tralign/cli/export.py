"""``tralign export``: write a Siamese model's embedding network as ONNX (embed.onnx)."""

from __future__ import annotations

from pathlib import Path

import typer

from tralign.cli.app import app
from tralign.cli.common import console


@app.command("export")
def export_command(
    model_dir: Path = typer.Argument(..., help="Model folder made by `tralign train`."),
    out: Path = typer.Option(None, help="ONNX file (default: MODEL_DIR/embed.onnx)."),
) -> None:
    """Export a Siamese model's embedding to ONNX; use it with `--method snn:runtime=onnx`."""
    from tralign.nn.export import export_onnx

    path = export_onnx(model_dir, out)
    console.print(f"wrote {path}", markup=False)
