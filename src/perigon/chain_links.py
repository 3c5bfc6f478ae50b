"""The URDF chain (--base-link, --tip-link) of the running command: what `perigon.model.load_robot`
takes for a URDF file named without its own links. A tiny module (no NumPy) so that the command
line can reset it before every command without importing the numerical code."""
from __future__ import annotations

from contextvars import ContextVar

#: --base-link / --tip-link of the running command, for every URDF it names (see `urdf_links`)
_URDF_LINKS: ContextVar[tuple[str | None, str | None]] = ContextVar("urdf_links", default=(None, None))


def urdf_links(base_link: str | None, tip_link: str | None) -> None:
    """Set the chain (--base-link, --tip-link) that `load_robot` takes from a URDF file without its
    own links, for the rest of this command (the CLI calls it once, before any robot is read)."""
    _URDF_LINKS.set((base_link, tip_link))


def current_urdf_links() -> tuple[str | None, str | None]:
    """The (base, tip) links `urdf_links` set for this command."""
    return _URDF_LINKS.get()
