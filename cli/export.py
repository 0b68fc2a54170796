"""``hdpg export``: a trained model -> the embeddable binary (or C array) of csrc/hdpg_model.h."""
import click

from ._options import model_argument


@click.command("export")
@model_argument
@click.option("--precision", type=click.Choice(["int16", "float32"]), default=None,
              help="Number format of the exported policy.  [default: int16; a blob: its own]")
@click.option("--format", "fmt", type=click.Choice(["bin", "c"]), default="bin",
              show_default=True,
              help="bin: the binary blob (a file for hdpg_run or a file system); "
                   "c: the same bytes as a const uint64_t C array (OUT ending in .h: "
                   "a header-only variant).")
@click.option("-o", "--output", "out", type=click.Path(dir_okay=False), required=True,
              help="Output file (refused if it exists, unless --force).")
@click.option("--force", is_flag=True, help="Overwrite OUT if it exists.")
@click.option("--no-critic", is_flag=True,
              help="Leave out the critic (M_re, M_im): 2·D values less; no V on the board.")
@click.option("--name", default="hdpg_model_data", show_default=True,
              help="C symbol of the array (--format c).")
@click.option("--projection", type=click.Choice(["stored", "generated"]), default="stored",
              show_default=True,
              help="generated (int16, a model trained with --projection hash): leave H and "
                   "B out; the board regenerates them from a 32-bit seed. (n + 1)·D·2 "
                   "bytes less flash for a slower act (docs/embedding.md).")
def export(model, precision, fmt, out, force, no_critic, name, projection):
    """Export MODEL (a model.npz) for the C runtime (csrc/hdpg_model.h,
    docs/embedding.md). The file is written atomically. `hdpg_run OUT` then
    prints the same actions as `hdpg predict MODEL --precision PRECISION`.
    MODEL may be a blob already (a policy learned by `make -C csrc m4-learn
    OUT=F`): it is checked and written as it is, as C with --format c.

    \b
    Examples:
      hdpg export model.npz --precision int16 -o policy.bin
      hdpg export model.npz --format c --name cheetah -o cheetah_model.c
      hdpg export model.npz --projection generated --format c -o walker_model.c
      echo "0 0 0 0" | csrc/build/hdpg_run policy.bin
      hdpg export board.bin --format c -o board_model.c
    """
    import os

    from hdpg.export import ExportError, export_model
    from hdpg.modelio import ModelFormatError
    if fmt == "c":
        from hdpg.export import is_c_identifier
        if not is_c_identifier(name):
            raise click.BadParameter(f"{name!r} is not a C identifier", param_hint="--name")
    if os.path.lexists(out) and not force:
        raise click.ClickException(f"{out} exists (use --force to overwrite)")
    try:
        given = click.get_current_context().get_parameter_source("projection")
        size = export_model(model, out, precision=precision, fmt=fmt, force=force,
                            critic=not no_critic, name=name,
                            projection=projection if given.name == "COMMANDLINE" else None)
    except (ModelFormatError, FileNotFoundError, FileExistsError, ExportError) as e:
        raise click.ClickException(str(e)) from None
    except OSError as e:
        raise click.ClickException(f"cannot write {out}: {e}") from None
    if precision is None:   # the blob's own (checked by export_model), or int16
        from hdpg.export import parse_blob, read_blob
        blob = read_blob(model)
        precision = parse_blob(blob)[0]["precision"] if blob else "int16"
    click.echo(f"wrote {out} ({precision}, {fmt}, model blob of {size} bytes)", err=True)
