"""``python -m comgrasp.cli``: the ``comgrasp`` command without its console script."""

from comgrasp.cli import main

main()
