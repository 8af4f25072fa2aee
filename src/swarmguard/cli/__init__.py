"""The ``swarmguard`` command line: one thin subcommand per verb, each a call into the API."""

from __future__ import annotations

from swarmguard.cli.app import app, main

__all__ = ["app", "main"]
