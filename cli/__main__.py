"""``python -m cli``: the ``damwatch`` command."""

from cli import main

main()
