"""``python -m swarmguard``: the same as the ``swarmguard`` command."""

from swarmguard.cli import main

main()
