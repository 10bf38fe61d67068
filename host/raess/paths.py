"""Where the project's shared files live (the DBC, the configuration), found from the package."""

from __future__ import annotations

import os
from pathlib import Path


def repo_root() -> Path:
    """The raess checkout: ``$RAESS_ROOT`` if set, else the folder above ``host/``."""
    env = os.environ.get("RAESS_ROOT")
    if env:
        return Path(env).resolve()
    return Path(__file__).resolve().parents[2]


def dbc_path() -> Path:
    return repo_root() / "protocol" / "raess.dbc"


def config_path() -> Path:
    return repo_root() / "config" / "raess.toml"


def schema_path() -> Path:
    return repo_root() / "config" / "raess.schema.json"


def firmware_binary() -> Path:
    return repo_root() / "firmware" / "build" / "native" / "raess-fw"
