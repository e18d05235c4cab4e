"""``python -m ehservo.cli``: the same as the ``ehservo`` command."""

from ehservo.cli import main

main()
