"""Configuration: one frozen dataclass per config section (``settings``), the TOML file with its
``--set`` overrides and restart rules (``loader``), and checked field expressions (``fields``)."""
