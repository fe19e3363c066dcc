"""``armtrack evaluate``: orientation error against the reference."""

import click

from armtrack.pipeline.evaluate import evaluate_file


@click.command("evaluate")
@click.argument("file", type=click.Path(dir_okay=False, allow_dash=True))
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of a table.")
def command(file: str, as_json: bool) -> None:
    """Total, heading and inclination RMSE (BROAD metric) of every orientation topic.

    The error is e = q_est (x) q_true^-1 in the world frame; RMSE over the movement samples
    where the file has /truth/<segment>/movement.

    \b
    Example:
      armtrack fuse trial.mcap -o fused.mcap && armtrack evaluate fused.mcap
    """
    ev = evaluate_file(file)
    click.echo(ev.to_json() if as_json else ev.to_text())
