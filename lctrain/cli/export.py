"""`lctrain export`: a checkpoint's model as ONNX, for runtimes without torch."""

from __future__ import annotations

import click

from lcprep.clikit import IntIn, OutPath


@click.command("export", short_help="Export a checkpoint's model to ONNX.")
@click.argument("checkpoint", type=click.Path(dir_okay=False))
@click.option("--onnx", "onnx_path", required=True, type=OutPath(folder=False),
              help="ONNX file to write (inputs by name, output 'probs', dynamic batch size).")
@click.option("--opset", type=IntIn(18, 30), default=None, help="ONNX opset (default: the exporter's).")
@click.option("--no-check", is_flag=True, help="Skip running the export in onnxruntime beside torch.")
def command(checkpoint, onnx_path, opset, no_check) -> None:
    """Export the model of CHECKPOINT (a run's best.pt or last.pt; every model kind) to ONNX with
    torch's exporter: all its parts fused as `lctrain eval` fuses them, one output `probs`
    (batch, classes), the batch size dynamic. Then, with onnxruntime installed, runs the export
    beside torch on a batch of inputs and prints the largest difference. docs/onnx.md gives each
    input's layout and normalisation. Needs the [onnx] extra.

    \b
    Example:
      lctrain export runs/demo/best.pt --onnx runs/demo/model.onnx
    """
    from lctrain.fit.export import export_onnx

    ex = export_onnx(checkpoint, onnx_path, opset=opset, check=not no_check)
    click.echo(f"export: {ex.path} ({ex.model}; classes {', '.join(ex.classes)})")
    for name, shape in ex.inputs.items():
        click.echo(f"  input  {name:<10} float32 [{', '.join(map(str, shape))}]")
    click.echo(f"  output probs      float32 [batch, {len(ex.classes)}] (softmax, fused over streams)")
    if ex.max_abs_diff is not None:
        click.echo(f"  onnxruntime vs torch: largest difference {ex.max_abs_diff:.2e}")
