"""``python -m aactool.cli``: the same as the ``aac`` command."""
from . import main

main()
