"""Run the ``mastic`` command: ``python -m masticate_cli``."""

from .cli import main

main()
