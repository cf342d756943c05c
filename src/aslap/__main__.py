"""``python -m aslap``: the same as the ``aslap`` console script."""

from aslap.cli import console_main

console_main()
