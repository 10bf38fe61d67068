"""The operator console: a Textual app that shows the host's status stream and sends operator commands."""

from __future__ import annotations

from raess.console.app import ConsoleApp

__all__ = ["ConsoleApp"]
