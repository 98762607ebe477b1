"""``python -m gbsrl_sb3`` runs the ``gbsrl`` command."""

from gbsrl_sb3.cli import main

main()
