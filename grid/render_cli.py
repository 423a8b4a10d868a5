"""``grid render``: the printable AprilTag floor grid (a command of the ``grid`` script)."""

from __future__ import annotations

import click

from grid.errors import LayoutError
from grid.render import parse_paper, render_grid
from hitme.cli import NONNEGATIVE, POSITIVE, PositiveInt, echo_json, progress, warn
from hitme.gridfile import FAMILIES, QUIET_BITS, get_family
from hitme.gridlayout import layout_grid


class _PaperType(click.ParamType):
    name = "paper"

    def convert(self, value, param, ctx):
        try:
            return parse_paper(str(value))
        except ValueError as exc:
            self.fail(str(exc), param, ctx)


@click.command("render")
@click.option("--size", type=POSITIVE, required=True, help="Grid side L, metres.")
@click.option("--cells", type=PositiveInt(1), required=True, help="Cells along each side.")
@click.option("--family", type=click.Choice(sorted(FAMILIES)), default="tag36h11",
              show_default=True, help="AprilTag family.")
@click.option("--tag-size", type=POSITIVE, default=0.12, show_default=True,
              help="Side of each tag's black border, metres.")
@click.option("--tag-every", type=PositiveInt(1), default=5, show_default=True,
              help="A tag at every N-th vertex in x and y.")
@click.option("--origin-tag", is_flag=True,
              help="Also put a tag at the robot's vertex (the origin).")
@click.option("--page", "paper", type=_PaperType(), default="a4", show_default=True,
              help="Paper: a4, a3, letter or roll:WIDTH_M.")
@click.option("--margin", type=NONNEGATIVE, default=0.01, show_default=True,
              help="Unprintable margin of the printer, metres.")
@click.option("--overlap", type=NONNEGATIVE, default=0.01, show_default=True,
              help="Floor strip shared by neighbouring pages, metres.")
@click.option("-o", "--outdir", type=click.Path(file_okay=False), required=True,
              help="Output folder (created if missing).")
@click.option("--force", is_flag=True, help="Replace existing outputs.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable summary on stdout.")
def render(size, cells, family, tag_size, tag_every, origin_tag, paper, margin, overlap,
           outdir, force, as_json) -> None:
    """Write a print-ready grid: grid.pdf (true scale, tiled pages), grid.json, overview.png.

    Tags sit at every --tag-every-th vertex, centred on it (moved inwards at the grid's
    edge), each with a white quiet zone of 2 bits; the robot's vertex at the origin gets none
    unless --origin-tag.

    Pages are tiled so that as few tags as possible straddle a seam (on a roll the strips'
    widths vary so that every seam falls between tag columns); those that do are reported on
    stderr (and under "split_tags" with --json).

    \b
    Examples:
      grid render --size 4 --cells 40 --page roll:0.914 -o floor/
      grid render --size 1 --cells 10 --tag-size 0.08 --tag-every 5 --page a3 -o floor/
    """
    cell = size / cells
    spacing = tag_every * cell
    footprint = tag_size * (1 + 2 * QUIET_BITS / get_family(family).border_bits)
    if footprint >= spacing:
        raise click.BadParameter(
            f"a {tag_size:g} m tag with its quiet zone ({footprint:.3g} m) is larger than the "
            f"tag cell of {tag_every} x {cell:g} m = {spacing:.3g} m (use smaller tags or a "
            f"larger --tag-every)",
            param_hint="--tag-size",
        )
    try:
        spec = layout_grid(size, cells, tag_size, tag_every, family, origin_tag)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--tag-size/--tag-every") from None
    try:
        result = render_grid(spec, outdir, paper, margin, overlap, force,
                             wrap_pages=lambda pages: progress(pages, len(pages), "pages"))
    except LayoutError as exc:
        raise click.BadParameter(str(exc), param_hint="--page") from None
    summary = {**result.summary(), "tags": len(spec.tags), "family": family}
    if result.split_tag_ids:
        larger = (f"a roll wider than {paper.width_m:g} m" if paper.length_m is None
                  else "roll paper (e.g. --page roll:0.914)")
        warn("grid render",
             f"{len(result.split_tag_ids)} of {len(spec.tags)} tags straddle a page seam: align "
             f"those pages with care, or use {larger} or a larger --overlap")
    if as_json:
        echo_json(summary)
        return
    click.echo(
        f"{len(spec.tags)} {family} tags on a {size:g} m x {cells} grid, "
        f"{summary['pages']} {paper.name} pages ({summary['rows']} rows x {summary['cols']} "
        f"columns)\n  {result.pdf}\n  {result.grid_json}\n  {result.overview}"
    )
