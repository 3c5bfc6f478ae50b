"""--base-link / --tip-link: the URDF chain options every command that reads a robot takes (this
module imports click only, so that `--help` stays light)."""
from __future__ import annotations

import click


def _set_link(which: int):
    def callback(ctx, param, value):
        if value is not None:
            from ..chain_links import current_urdf_links, urdf_links

            links = list(current_urdf_links())
            links[which] = value
            urdf_links(*links)
        return value
    return callback


def urdf_link_options(command):
    """--base-link / --tip-link: the chain of every URDF robot the command reads (a URDF whose tree has
    more than one leaf needs --tip-link); they hold for this command only."""
    import functools

    inner = command

    @functools.wraps(inner)
    def command(*args, **kwargs):
        from ..chain_links import urdf_links

        try:
            return inner(*args, **kwargs)
        finally:
            urdf_links(None, None)

    command = click.option("--tip-link", default=None, expose_value=False, callback=_set_link(1), is_eager=True,
                           help="URDF robots: the link the chain ends at (the flange/TCP; default: the tree's one "
                                "leaf).")(command)
    return click.option("--base-link", default=None, expose_value=False, callback=_set_link(0), is_eager=True,
                        help="URDF robots: the link the chain starts at (default: the tree's root).")(command)
