"""Configuration: one frozen dataclass per config section (``settings``: defaults, one-line docs,
checks), the TOML file with its ``--set`` overrides and restart rules (``loader``), checked field
expressions phi(x, y), delta0(x, y) (``fields``) and the ``a:b:n`` ranges of the commands
(``ranges``)."""
from .loader import Config, defaults, load, load_saved
from .settings import *  # noqa: F403  (the section dataclasses: settings.__all__)
from .settings import __all__ as _sections

__all__ = ["Config", "load", "load_saved", "defaults", *_sections]
